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
