"""Fuzz the station's inbound parsers: its MAVLink receive path and its Qualisys adapter.

Bounded (about 200 examples each); ``scripts/fuzz_campaign.py`` runs the same inputs
for longer. See :mod:`tests.fuzzing` for the inputs and :mod:`tests.fuzz_targets`
for the properties.
"""

from __future__ import annotations

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from links.signing import key_from_passphrase
from tests.fuzz_targets import QualisysTarget, StationTarget
from tests.fuzzing import mavlink_datagram, qtm_data_payload

FUZZ = settings(max_examples=200, deadline=None, database=None, phases=[Phase.generate],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_station_receive_path_survives_hostile_datagrams():
    target = StationTarget()

    @FUZZ
    @given(mavlink_datagram())
    def run(data: bytes) -> None:
        target.feed(data)

    try:
        run()
    finally:
        target.close()


def test_signed_station_counts_and_refuses_every_unsigned_datagram():
    target = StationTarget(signing_key=key_from_passphrase("fuzz"))

    @FUZZ
    @given(st.lists(mavlink_datagram(), min_size=1, max_size=5))
    def run(datagrams: list[bytes]) -> None:
        received = target.link.telemetry().counters.messages_received
        for data in datagrams:
            target.feed(data)
        # only the good (signed) ATTITUDE after each datagram got in
        assert target.link.telemetry().counters.messages_received == received + len(datagrams)

    try:
        run()
    finally:
        target.close()


def test_qualisys_adapter_survives_hostile_packets():
    target = QualisysTarget()

    @FUZZ
    @given(qtm_data_payload())
    def run(payload: bytes) -> None:
        target.feed(payload)

    try:
        run()
    finally:
        target.close()
