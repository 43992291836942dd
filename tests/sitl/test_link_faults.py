"""The radio's faults (:mod:`sitl.link_faults`): one rule for both vehicle endpoints."""

from __future__ import annotations

import pytest

from sitl.crazyflie.endpoint import CrtpCounts, CrtpEndpoint
from sitl.link_faults import LinkFaults
from sitl.mavlink_endpoint import EndpointCounts, MavlinkEndpoint, parse_uri


def test_both_endpoints_drop_the_same_datagrams_for_the_same_seed() -> None:
    mav = MavlinkEndpoint([parse_uri("udp:127.0.0.1:0")], loss=0.3, seed=7)
    cf = CrtpEndpoint(port=0, loss=0.3, seed=7)
    try:
        verdicts = []
        for link in (mav.faults, cf.faults):
            verdicts.append(
                [link.inbound(0.01 * i) is None for i in range(200)]
                + [link.outbound(b"x", 0.01 * i) is None for i in range(200)]
            )
        assert verdicts[0] == verdicts[1]
        assert 0 < sum(verdicts[0]) < 400
        assert mav.stats.lost_in == cf.stats.lost_in > 0
        assert mav.stats.lost_out == cf.stats.lost_out > 0
    finally:
        mav.close()
        cf.close()


def test_a_blackout_drops_without_a_draw_and_latency_keeps_the_order() -> None:
    stats = CrtpCounts()
    faults = LinkFaults("CRTP", stats, latency_s=0.05, blackouts=[(1.0, 0.5)])
    assert faults.inbound(1.2) is None and faults.outbound(b"a", 1.49) is None
    assert (stats.blackout_in, stats.blackout_out, stats.lost_in, stats.lost_out) == (1, 1, 0, 0)
    assert faults.inbound(2.0) == pytest.approx(2.05)
    for payload, t in ((b"1", 2.0), (b"2", 2.0), (b"3", 2.01)):
        assert faults.outbound(payload, t) is None  # queued
    assert faults.next_due_s() == pytest.approx(2.05)
    assert list(faults.due(2.05)) == [b"1", b"2"]
    assert list(faults.due(2.1)) == [b"3"] and faults.next_due_s() is None


@pytest.mark.parametrize("protocol", ["MAVLink", "CRTP"])
def test_bad_knobs_are_refused_naming_the_protocol(protocol: str) -> None:
    with pytest.raises(ValueError, match=f"{protocol} loss"):
        LinkFaults(protocol, EndpointCounts(), loss=1.0)
    with pytest.raises(ValueError, match=f"{protocol} latency_s"):
        LinkFaults(protocol, EndpointCounts(), latency_s=float("nan"))


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_a_batching_endpoint_sends_the_same_frames_in_fewer_datagrams(loss) -> None:
    """With ``batch_bytes`` what is sent until ``flush`` goes out in datagrams of at most
    that size, the frames in order and byte for byte those of an endpoint that sends each
    at once; loss still draws per message, so both lose the same ones."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    received = {}
    for batch_bytes in (0, 300):
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        link = MavlinkEndpoint(
            [parse_uri(f"udpout:127.0.0.1:{peer.getsockname()[1]}")],
            loss=loss,
            seed=3,
            batch_bytes=batch_bytes,
        )
        try:
            for i in range(40):
                link.send(link.encoder.attitude_encode(i, 0.1 * i, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
            before = link.stats.datagrams_out  # the full batches went out as they filled
            link.flush()
            assert link.stats.datagrams_out == before + (1 if batch_bytes else 0)
            peer.settimeout(1.0)
            datagrams = [peer.recv(65535) for _ in range(link.stats.datagrams_out)]
        finally:
            link.close()
            peer.close()
        assert all(len(d) <= (batch_bytes or 65535) for d in datagrams)
        parser = mavlink.MAVLink(None)
        frames = []
        for d in datagrams:
            frames += [m.time_boot_ms for m in parser.parse_buffer(d) or []]
        received[batch_bytes] = (frames, b"".join(datagrams), len(datagrams))
    (frames, data, count), (frames_b, data_b, count_b) = received[0], received[300]
    assert frames == frames_b and data == data_b and 0 < count_b < count
    assert (len(frames) < 40) == (loss > 0)
