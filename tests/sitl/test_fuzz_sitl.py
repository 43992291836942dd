"""Fuzz the SITL's inbound parsers: its MAVLink endpoint (with the handlers behind it)
and its QTM RT server.

Bounded (about 200 examples each); ``scripts/fuzz_campaign.py`` runs the same inputs
for longer. See :mod:`tests.fuzzing` and :mod:`tests.fuzz_targets`.
"""

from __future__ import annotations

import pytest
from hypothesis import strategies as st

from tests.fuzz_targets import QtmTarget, SitlTarget
from tests.fuzzing import fuzz, mavlink_datagram, qtm_client_bytes


@pytest.mark.bad_setpoints("a fuzzer: sends the SITL setpoints with NaN, inf and huge fields")
def test_sitl_endpoint_survives_hostile_datagrams():
    fuzz(SitlTarget(), mavlink_datagram())


def test_signed_sitl_refuses_every_unsigned_datagram():
    def nothing_changes(target: SitlTarget, datagrams: list[bytes]) -> None:
        sim = target.sim
        before = (sim.commander.armed, sim.commander.mode, sim.stats.commands)
        for data in datagrams:
            target.feed(data)
        assert (sim.commander.armed, sim.commander.mode, sim.stats.commands) == before

    fuzz(
        SitlTarget(signing_key_passphrase="fuzz"),
        st.lists(mavlink_datagram(), min_size=1, max_size=5),
        nothing_changes,
    )


def test_qtm_server_survives_hostile_clients():
    fuzz(QtmTarget(), qtm_client_bytes())
