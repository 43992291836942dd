"""Fuzz the SITL's inbound parsers: its MAVLink endpoint (with the handlers behind it)
and its QTM RT server.

Bounded (about 200 examples each); ``scripts/fuzz_campaign.py`` runs the same inputs
for longer. See :mod:`tests.fuzzing` and :mod:`tests.fuzz_targets`.
"""

from __future__ import annotations

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from tests.fuzz_targets import QtmTarget, SitlTarget
from tests.fuzzing import mavlink_datagram, qtm_client_bytes

FUZZ = settings(max_examples=200, deadline=None, database=None, phases=[Phase.generate],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_sitl_endpoint_survives_hostile_datagrams():
    target = SitlTarget()

    @FUZZ
    @given(mavlink_datagram())
    def run(data: bytes) -> None:
        target.feed(data)

    try:
        run()
    finally:
        target.close()


def test_signed_sitl_refuses_every_unsigned_datagram():
    target = SitlTarget(signing_key_passphrase="fuzz")

    @FUZZ
    @given(st.lists(mavlink_datagram(), min_size=1, max_size=5))
    def run(datagrams: list[bytes]) -> None:
        sim = target.sim
        before = (sim.commander.armed, sim.commander.mode, sim.stats.commands)
        for data in datagrams:
            target.feed(data)
        assert (sim.commander.armed, sim.commander.mode, sim.stats.commands) == before

    try:
        run()
    finally:
        target.close()


def test_qtm_server_survives_hostile_clients():
    target = QtmTarget()

    @FUZZ
    @given(qtm_client_bytes())
    def run(data: bytes) -> None:
        target.feed(data)

    try:
        run()
    finally:
        target.close()
