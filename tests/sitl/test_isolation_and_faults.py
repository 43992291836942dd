"""sitl stands alone (imports no controllers/links/groundstation); the battery and loss knobs."""

from __future__ import annotations

import select
import subprocess
import sys
from pathlib import Path

import numpy as np

from sitl.battery import Battery, BatteryParams
from sitl.dynamics import PlantState
from sitl.mavlink_endpoint import MavlinkEndpoint, parse_uri
from sitl.px4_modes import LAND, Commander, MavResult, Setpoint

ROOT = Path(__file__).resolve().parents[2]


def test_sitl_imports_no_controllers_links_groundstation_or_cflib():
    code = (
        "import sys, pkgutil, importlib, sitl\n"
        "for m in pkgutil.walk_packages(sitl.__path__, 'sitl.'):\n"
        "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
        "assert 'sitl.crazyflie.simulation' in sys.modules\n"
        "bad = [n for n in sys.modules if n.split('.')[0] in "
        "('controllers', 'links', 'groundstation', 'cflib')]\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_battery_runs_down_and_the_vehicle_lands():
    battery = Battery(BatteryParams(capacity_mah=1.0, drain_factor=1.0))
    c = Commander()
    level = (1.0, 0.0, 0.0, 0.0)
    ground = PlantState(0.0, np.zeros(3), np.zeros(3), level, True)
    air = PlantState(0.0, np.array([0.0, 0.0, -1.0]), np.zeros(3), level, False)
    assert c.on_command(0.0, 400, (1, 0, 0, 0, 0, 0, 0), ground) == MavResult.ACCEPTED
    c.on_setpoint(0.0, Setpoint(level, None, 0.5))
    c.on_command(0.0, 176, (129, 6, 0, 0, 0, 0, 0), ground)
    t = 0.0
    while battery.fraction > 0.05:
        t += 0.01
        battery.drain(0.01, 0.5, True)
        c.on_setpoint(t, Setpoint(level, None, 0.5))
        c.update(t, air, battery.fraction)
    assert c.mode == LAND
    texts = [text for _, text in c.drain_events()]
    assert any(text.startswith("Low battery") for text in texts)
    assert "Failsafe: battery critical, landing" in texts
    assert battery.voltage_v < 3.4


def test_mavlink_loss_drops_about_the_configured_share():
    a = MavlinkEndpoint([parse_uri("udp:127.0.0.1:0")], loss=0.5, seed=1)
    b = MavlinkEndpoint([parse_uri("udp:127.0.0.1:0")])
    try:
        port = int(a.bound_uris()[0].rsplit(":", 1)[1])
        b._sockets[0].peer = ("127.0.0.1", port)  # b sends to a
        got = []
        for _ in range(400):  # one at a time: a burst would overflow the socket buffer
            b.send(b.encoder.heartbeat_encode(6, 8, 0, 0, 0), 0.0)
            select.select(a.sockets, [], [], 1.0)
            got += a.read(a.sockets[0], 0.0)
        assert a.stats.datagrams_in == 400 and a.stats.lost_in + len(got) == 400
        assert 140 < a.stats.lost_in < 260
    finally:
        a.close()
        b.close()
