"""Fuzz the station's inbound parsers: its MAVLink receive path and its Qualisys adapter.

Bounded (about 200 examples each); ``scripts/fuzz_campaign.py`` runs the same inputs
for longer. See :mod:`tests.fuzzing` for the inputs and :mod:`tests.fuzz_targets`
for the properties.
"""

from __future__ import annotations

import struct

from hypothesis import strategies as st

from links.signing import key_from_passphrase
from tests.fuzz_targets import QualisysTarget, StationTarget
from tests.fuzzing import fuzz, mavlink_datagram, qtm_data_payload


def test_station_receive_path_survives_hostile_datagrams():
    fuzz(StationTarget(), mavlink_datagram())


def test_signed_station_counts_and_refuses_every_unsigned_datagram():
    def only_the_signed_frames_get_in(target: StationTarget, datagrams: list[bytes]) -> None:
        received = target.link.telemetry().counters.messages_received
        for data in datagrams:
            target.feed(data)
        # only the good (signed) ATTITUDE after each datagram got in
        assert target.link.telemetry().counters.messages_received == received + len(datagrams)

    fuzz(
        StationTarget(signing_key=key_from_passphrase("fuzz")),
        st.lists(mavlink_datagram(), min_size=1, max_size=5),
        only_the_signed_frames_get_in,
    )


def test_qualisys_adapter_survives_hostile_packets():
    fuzz(QualisysTarget(), qtm_data_payload())


def test_qualisys_adapter_survives_the_packets_that_broke_qtm_rt():
    # what the fuzzer found, fed every time: a data header cut short (qtm-rt raised and
    # the connection ended) and 2^32 - 1 components of size 0 (qtm-rt looped for ever)
    target = QualisysTarget()
    try:
        for payload in (struct.pack("<qI", 0, 1), struct.pack("<qIIII", 0, 1, 2**32 - 1, 0, 5)):
            target.feed(payload)
        assert target.source.packets_rejected == 2
        assert target.sdk_parses == 2  # only the good frame after each reached qtm-rt
    finally:
        target.close()
