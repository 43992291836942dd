"""The fleet SITL: N vehicles in one process, each on its own MAVLink endpoint and system id,
all bodies in one QTM stream, one lockstep clock, sphere collisions, per-vehicle faults."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import math
import signal
import xml.etree.ElementTree as ET

import pytest

from sitl import cli
from sitl import quaternion as quat
from sitl.config import FaultConfig, MocapConfig, SitlConfig
from sitl.fleet_config import FleetConfig, fleet_config
from tests.sitl.fleet_support import (
    FleetPeer,
    Plan,
    RawQtm,
    RunningFleet,
    armed_after_statustext,
    fly_fleet,
    start_sitl_process,
)
from tests.support.waits import WAIT_S, wait_until


def _world(**changes) -> SitlConfig:
    return SitlConfig(
        mavlink=("udp:127.0.0.1:0",), mocap=MocapConfig(port=0), lockstep=True, **changes
    )


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def climb_and_pitch(pitch_rad: float) -> Plan:
    """Climb, settle, then tilt by ``pitch_rad`` (FRD: negative = nose down, go north)."""

    def plan(t_s: float) -> tuple[tuple[float, float, float, float], float]:
        if t_s < 0.8:
            return quat.IDENTITY, 0.6
        if t_s < 1.6:
            return quat.IDENTITY, 0.44
        return quat.from_euler(0.0, pitch_rad, 0.0), 0.5 / math.cos(pitch_rad)

    return plan


@pytest.fixture
def fleets():
    """Start fleets (``fleets(config)``) and peers; all stopped and closed at teardown."""
    running: list[RunningFleet] = []
    closers: list = []

    def start(config: FleetConfig, **kwargs) -> RunningFleet:
        r = RunningFleet(config, **kwargs)
        running.append(r)
        return r

    start.peer = lambda port, k: _keep(closers, FleetPeer(port, k))
    start.qtm = lambda port: _keep(closers, RawQtm(port))
    yield start
    for c in closers:
        c.close()
    for r in running:
        r.close()


def _keep(closers: list, thing):
    closers.append(thing)
    return thing


# -- the configuration ----------------------------------------------------------------------


def test_vehicle_k_has_system_id_k_its_port_seed_body_and_start():
    world = SitlConfig(mavlink=("udp:127.0.0.1:14550", "udpout:127.0.0.1:14540"), seed=7)
    fleet = fleet_config(world, 3, spacing_m=0.5)
    assert [v.vehicle.system_id for v in fleet.vehicles] == [1, 2, 3]
    assert [v.seed for v in fleet.vehicles] == [7, 8, 9]
    assert fleet.bodies == ("v1", "v2", "v3")
    assert fleet.vehicles[2].mavlink == ("udp:127.0.0.1:14552", "udpout:127.0.0.1:14542")
    assert [v.vehicle.start_position_ned for v in fleet.vehicles] == [
        (0.0, 0.0, 0.0),
        (0.5, 0.0, 0.0),
        (1.0, 0.0, 0.0),
    ]
    # vehicle 1 is the single vehicle, but for its body's name
    assert fleet.vehicles[0].vehicle == world.vehicle and fleet.vehicles[0].mavlink == world.mavlink
    # starts are in the mocap's world: y left (west) is -east
    starts = fleet_config(world, 2, starts_xy=[(1.0, 2.0), (-1.0, 0.5)], bodies=["a", "b"])
    assert [v.vehicle.start_position_ned for v in starts.vehicles] == [
        (1.0, -2.0, 0.0),
        (-1.0, -0.5, 0.0),
    ]
    assert starts.bodies == ("a", "b")


def test_fault_options_go_to_the_fault_vehicle_only():
    args = _parse("--vehicles", "3", "--fault-vehicle", "2", "--mocap-dropout", "1:0.5")
    fleet = cli.fleet_config_from_args(args)
    assert [v.mocap.dropouts for v in fleet.vehicles] == [(), ((1.0, 0.5),), ()]
    everyone = cli.fleet_config_from_args(_parse("--vehicles", "2", "--mocap-dropout", "1:0.5"))
    assert [v.mocap.dropouts for v in everyone.vehicles] == [((1.0, 0.5),)] * 2


def test_each_fault_vehicle_gets_the_options_after_it_on_top_of_everyones():
    args = _parse(
        *("--vehicles", "3", "--mocap-dropout", "1:0.5", "--mavlink-loss", "0.1"),
        *("--fault-vehicle", "2", "--mocap-dropout", "3:1", "--mocap-dropout", "5:1"),
        *("--fault-vehicle", "3", "--mavlink-loss", "0.3", "--wind", "1,0,0"),
    )
    v1, v2, v3 = cli.fleet_config_from_args(args).vehicles
    assert v1.mocap.dropouts == v3.mocap.dropouts == ((1.0, 0.5),)
    assert v2.mocap.dropouts == ((1.0, 0.5), (3.0, 1.0), (5.0, 1.0))  # added to everyone's
    assert (v1.faults.mavlink_loss, v2.faults.mavlink_loss, v3.faults.mavlink_loss) == (
        0.1,
        0.1,
        0.3,  # instead of everyone's
    )
    assert (v1.faults.wind_ned, v2.faults.wind_ned, v3.faults.wind_ned) == (
        None,
        None,
        (1.0, 0.0, 0.0),
    )
    # and the single vehicle reads the same options as before
    single = cli.config_from_args(_parse("--mocap-dropout", "1:0.5", "--mocap-dropout", "2:1"))
    assert single.mocap.dropouts == ((1.0, 0.5), (2.0, 1.0))


def test_the_fault_options_fault_vehicle_restricts_are_options_and_faults():
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    scoped = {a.dest for a in parser._actions if isinstance(a, cli._Fault)}
    assert scoped == set(cli.FAULT_OPTIONS)
    # each one changes the vehicle it is given to, and only that one
    values = {
        "--mocap-dropout": "1:1",
        "--mocap-glitch": "1:1:nan",
        "--mocap-noise": "0.01",
        "--mocap-rot-noise": "0.01",
        "--mocap-latency": "0.01",
        "--mavlink-loss": "0.1",
        "--mavlink-latency": "0.01",
        "--mavlink-blackout": "1:1",
        "--wind": "1,0,0",
        "--gust-std": "0.1",
        "--battery-drain": "2",
        "--battery-capacity": "100",
    }
    assert len(values) == len(cli.FAULT_OPTIONS)
    plain = cli.fleet_config_from_args(_parse("--vehicles", "2")).vehicles
    for option, value in values.items():
        args = _parse("--vehicles", "2", "--fault-vehicle", "2", option, value)
        v1, v2 = cli.fleet_config_from_args(args).vehicles
        assert v1 == plain[0], option
        assert v2 != plain[1], option


@pytest.mark.parametrize(
    "argv,named",
    [
        (["--vehicles", "0"], "--vehicles 0"),
        (["--vehicles", "2", "--bodies", "a"], "--bodies 'a'"),
        (["--vehicles", "2", "--bodies", "a,a"], "each name once"),
        (["--vehicles", "2", "--bodies", "a,b<"], "'b<'"),
        (["--vehicles", "2", "--fault-vehicle", "3", "--wind", "1,0,0"], "--fault-vehicle 3"),
        (["--vehicles", "2", "--fault-vehicle", "2"], "no fault option follows it"),
        (["--vehicles", "2", "--starts", "0,0;1"], "'1'"),
        (["--vehicles", "2", "--starts", "0,0"], "1 positions for 2"),
        (["--vehicles", "2", "--collision-radius", "0"], "collision radius"),
        (["--vehicles", "2", "--spacing", "nan"], "--spacing nan"),
        (["--vehicles", "2", "--mavlink", "udp:127.0.0.1:65535"], "65536"),
        (["--vehicles", "2", "--mocap-body", "x"], "--bodies"),
        (["--vehicles", "2", "--vehicle", "crazyflie"], "crazyflie"),
    ],
)
def test_a_bad_fleet_option_is_named(argv, named):
    with pytest.raises(cli.SitlConfigError, match=named.replace("(", r"\(")):
        cli.fleet_config_from_args(_parse(*argv))


def test_one_vehicle_without_fleet_options_is_the_single_vehicle():
    assert not cli.is_fleet(_parse())
    assert not cli.is_fleet(_parse("--vehicles", "1"))
    assert cli.is_fleet(_parse("--vehicles", "2"))
    assert cli.is_fleet(_parse("--vehicles", "1", "--bodies", "cf1"))


# -- endpoints and the one mocap stream -----------------------------------------------------


def test_each_vehicle_answers_on_its_own_port_with_its_own_system_id(fleets):
    fleet = fleets(fleet_config(_world(), 3))
    ports = [fleet.port(k) for k in (1, 2, 3)]
    assert len(set(ports)) == 3
    for k, port in enumerate(ports, start=1):
        peer = fleets.peer(port, k)
        beat = peer.wait_for("HEARTBEAT", poke=peer.heartbeat)
        assert beat.get_srcSystem() == k
        assert peer.command(400, 1) == 0  # armed: addressed to k, answered by k
        ack = next(m for m in peer.received if m.get_type() == "COMMAND_ACK")
        assert ack.get_srcSystem() == k
    assert [v.commander.armed for v in fleet.sim.vehicles] == [True, True, True]


def test_one_qtm_stream_carries_every_body_at_its_start(fleets):
    qtm_rt = pytest.importorskip("qtm_rt", reason="qtm-rt not installed")
    world = dataclasses.replace(_world(profile="ideal"), lockstep=False, speed=4.0)
    fleet = fleets(fleet_config(world, 3, spacing_m=0.75))

    async def read() -> tuple[str, list]:
        connection = await qtm_rt.connect("127.0.0.1", fleet.mocap_port, timeout=WAIT_S)
        assert connection is not None
        try:
            xml = (await connection.get_parameters(parameters=["6d"])).decode()
            done = asyncio.get_running_loop().create_future()
            await connection.stream_frames(
                frames="allframes",
                components=["6d"],
                on_packet=lambda p: done.done() or done.set_result(p),
            )
            packet = await asyncio.wait_for(done, WAIT_S)
            await connection.stream_frames_stop()
        finally:
            connection.disconnect()
        return xml, packet.get_6d()

    xml, (info, bodies) = asyncio.run(read())
    assert [e.text for e in ET.fromstring(xml).findall("*/Body/Name")] == ["v1", "v2", "v3"]
    assert info.body_count == 3
    positions = [(p.x, p.y, p.z) for p, _ in bodies]
    for k, position in enumerate(positions):
        assert position == pytest.approx((750.0 * k, 0.0, 0.0), abs=1e-3)


def test_every_streaming_client_gets_the_same_frames(fleets):
    fleet = fleets(fleet_config(_world(profile="ideal"), 2))
    a, b = fleets.qtm(fleet.mocap_port), fleets.qtm(fleet.mocap_port)
    a.stream()
    b.stream()
    frames_a = [a.next_frame() for _ in range(60)]
    frames_b = [b.next_frame() for _ in range(30)]
    by_number = {f.number: f.raw for f in frames_a}
    assert frames_b[-1].number <= frames_a[-1].number
    assert all(by_number[f.number] == f.raw for f in frames_b)


# -- lockstep -----------------------------------------------------------------------------


def _fly_three(fleets, seed: int, gust_std: float = 0.2, until_s: float = 2.0):
    config = fleet_config(
        _world(seed=seed, faults=FaultConfig(gust_std=gust_std)), 3, spacing_m=1.0
    )
    fleet = fleets(config, record_trajectory=True)
    peers = [fleets.peer(fleet.port(k), k) for k in (1, 2, 3)]
    for peer in peers:
        peer.arm_offboard()
    qtm = fleets.qtm(fleet.mocap_port)
    frames = fly_fleet(qtm, {p: climb_and_pitch(0.0) for p in peers}, until_s)
    qtm.stop()
    return fleet, frames


def test_a_peer_answering_all_three_flies_all_three(fleets):
    fleet, frames = _fly_three(fleets, seed=3)
    sim = fleet.sim
    assert [f.number for f in frames] == list(range(len(frames)))  # every frame, in order
    assert all(f.t_us == f.number * 10_000 for f in frames)
    assert all(all(f.tracked(i) for i in range(3)) for f in frames)
    assert sim.stats.lockstep_timeouts <= 1  # the last, when the client stops
    assert sim.stats.lockstep_releases >= len(frames) - 1
    for v in sim.vehicles:
        assert v.commander.armed
        assert min(p.position_ned[2] for p in v.trajectory) < -0.3  # it flew
        assert v.stats.setpoints >= len(frames)


def test_same_seed_same_trajectories_and_each_vehicle_its_own_noise(fleets):
    a, frames_a = _fly_three(fleets, seed=5)
    b, frames_b = _fly_three(fleets, seed=5)
    end_us = frames_a[-1].t_us
    for va, vb in zip(a.sim.vehicles, b.sim.vehicles, strict=True):
        ta = [p for p in va.trajectory if p.time_us <= end_us]
        tb = [p for p in vb.trajectory if p.time_us <= end_us]
        assert ta == tb  # exact, every frame
    assert [f.raw for f in frames_a] == [f.raw for f in frames_b]
    # the same plan, but each vehicle's own gusts (seed + k - 1)
    v1, v2 = a.sim.vehicles[0].trajectory, a.sim.vehicles[1].trajectory
    assert [p.velocity_ned for p in v1] != [p.velocity_ned for p in v2]


def test_vehicle_1_of_a_fleet_flies_exactly_as_the_single_vehicle(fleets, start_sim):
    world = _world(seed=5, faults=FaultConfig(gust_std=0.2))
    single = start_sim(world, record_trajectory=True)
    fleet = fleets(fleet_config(world, 2), record_trajectory=True)
    for running, ports in (
        (single, [single.mavlink_port]),
        (fleet, [fleet.port(1), fleet.port(2)]),
    ):
        peers = [fleets.peer(port, k) for k, port in enumerate(ports, start=1)]
        for peer in peers:
            peer.arm_offboard()
        qtm = fleets.qtm(running.mocap_port)
        fly_fleet(qtm, dict.fromkeys(peers, climb_and_pitch(-0.05)), 2.0)
        qtm.stop()
    alone = [p for p in single.sim.trajectory if p.time_us <= 2_000_000]
    first = [p for p in fleet.sim.vehicles[0].trajectory if p.time_us <= 2_000_000]
    assert len(alone) == 201 and first == alone  # exact: its seed, start, id and plant
    assert min(p.position_ned[2] for p in alone) < -0.3


def test_a_vehicle_no_station_talks_to_is_not_waited_for_until_it_is(fleets):
    config = fleet_config(_world(profile="ideal", lockstep_timeout_s=0.2), 3)
    fleet = fleets(config)
    p1, p2 = fleets.peer(fleet.port(1), 1), fleets.peer(fleet.port(2), 2)
    for peer in (p1, p2):
        peer.arm_offboard()
    qtm = fleets.qtm(fleet.mocap_port)
    plans = {p1: climb_and_pitch(0.0), p2: climb_and_pitch(0.0)}
    frames = fly_fleet(qtm, plans, 0.3)
    assert len(frames) == 31
    assert fleet.sim.stats.lockstep_timeouts == 0
    assert fleet.sim.vehicles[2].stats.frames_published >= 31  # its body was in every frame
    # once a station talks to vehicle 3 and leaves its frames unanswered, they are waited for
    p3 = fleets.peer(fleet.port(3), 3)
    p3.heartbeat()
    more = fly_fleet(qtm, plans, 0.36, first_frame=False)
    assert [f.number for f in more] == list(range(31, 37))
    assert fleet.sim.stats.lockstep_timeouts >= 4


def test_a_mocap_dropout_of_one_vehicle_leaves_the_other_bodies(fleets):
    args = _parse(
        *("--vehicles", "3", "--fault-vehicle", "2", "--mocap-dropout", "0.5:0.25"),
        *("--lockstep", "--mavlink", "udp:127.0.0.1:0", "--mocap-port", "0"),
    )
    fleet = fleets(cli.fleet_config_from_args(args))
    peers = [fleets.peer(fleet.port(k), k) for k in (1, 2, 3)]
    for peer in peers:
        peer.arm_offboard()
    qtm = fleets.qtm(fleet.mocap_port)
    frames = fly_fleet(qtm, {p: climb_and_pitch(0.0) for p in peers}, 1.0)
    assert [f.number for f in frames] == list(range(101))  # no frame is missing
    for f in frames:
        inside = 500_000 <= f.t_us < 750_000
        assert (f.tracked(0), f.tracked(1), f.tracked(2)) == (True, not inside, True), f.t_us
    assert [v.stats.frames_dropped for v in fleet.sim.vehicles] == [0, 25, 0]
    assert fleet.sim.stats.lockstep_timeouts == 0  # vehicle 2 was not waited for meanwhile


def test_a_link_blackout_of_one_vehicle_leaves_the_others(fleets):
    args = _parse(
        *("--vehicles", "2", "--fault-vehicle", "2", "--mavlink-blackout", "0:100"),
        *("--lockstep", "--mavlink", "udp:127.0.0.1:0", "--mocap-port", "0"),
    )
    fleet = fleets(cli.fleet_config_from_args(args))
    p1, p2 = fleets.peer(fleet.port(1), 1), fleets.peer(fleet.port(2), 2)
    p2.heartbeat()
    assert p1.command(400, 1) == 0  # vehicle 1 hears and answers
    v1, v2 = fleet.sim.vehicles
    wait_until(lambda: v2.link.stats.blackout_in >= 1, WAIT_S, "blacked out on vehicle 2")
    assert v1.link.stats.blackout_in == 0 and v2.stats.commands == 0
    assert v1.commander.armed and not v2.commander.armed


# -- collisions, through the process ---------------------------------------------------------


def _vehicles_field(text: str) -> list[tuple[str, int, int]]:
    """``v1@udp:127.0.0.1:P#1,...`` as (body, port, system id)."""
    out = []
    for item in text.split(","):
        body, rest = item.split("@")
        uri, sysid = rest.split("#")
        kind, host, port = uri.split(":")
        assert (kind, host) == ("udp", "127.0.0.1")
        out.append((body, int(port), int(sysid)))
    return out


def _fly_pair(spacing_m: float, pitches: tuple[float, float], until_s: float):
    proc, fields = start_sitl_process(
        "--vehicles",
        "2",
        "--profile",
        "ideal",
        "--spacing",
        str(spacing_m),
        "--mavlink",
        "udp:127.0.0.1:0",
        "--mocap-port",
        "0",
        "--lockstep",
    )
    peers, qtm = [], None
    try:
        vehicles = _vehicles_field(fields["vehicles"])
        assert [(b, s) for b, _, s in vehicles] == [("v1", 1), ("v2", 2)]
        assert fields["mavlink"] == f"udp:127.0.0.1:{vehicles[0][1]}"
        peers = [FleetPeer(port, sysid) for _, port, sysid in vehicles]
        for peer in peers:
            peer.arm_offboard()
        qtm = RawQtm(int(fields["mocap"].split(":")[1]))
        plans = {p: climb_and_pitch(pitch) for p, pitch in zip(peers, pitches, strict=True)}
        frames = fly_fleet(qtm, plans, until_s)
        qtm.stop()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(WAIT_S) == 0, proc.stderr_tail()
        stdout = proc.stdout().splitlines()
        reports = [line for line in stdout if line.startswith("SITL FLEET REPORT ")]
        assert len(reports) == 1, stdout
        report = json.loads(reports[0].removeprefix("SITL FLEET REPORT "))
        return report, proc.stderr(), peers, frames
    finally:
        for peer in peers:
            peer.close()
        if qtm is not None:
            qtm.close()
        proc.kill()


def test_two_vehicles_flown_into_each_other_collide_once_and_drop():
    # v1 at x = 0 goes north, v2 at x = 1 m goes south: they meet halfway
    report, stderr, (p1, p2), frames = _fly_pair(1.0, (-0.15, 0.15), until_s=4.5)
    assert report["vehicles"] == 2
    assert len(report["collisions"]) == 1, report
    collision = report["collisions"][0]
    assert collision["bodies"] == ["v1", "v2"]
    assert 0.15 < collision["distance_m"] < 0.2  # caught within 5 cm of first contact
    assert 1.6 < collision["t_s"] < 4.5
    assert report["min_separation_m"] <= collision["distance_m"]
    lines = [line for line in stderr.splitlines() if line.startswith("SITL COLLISION ")]
    assert lines == [
        f"SITL COLLISION t={collision['t_s']:.3f} v1 v2 d={collision['distance_m']:.3f}"
    ]
    # both say so, are disarmed at once and report it, and end on the floor
    for peer, other in ((p1, "v2"), (p2, "v1")):
        armed = armed_after_statustext(peer, f"collision with {other}")
        assert armed and not any(armed), "no disarmed HEARTBEAT after the collision"
    for index in (0, 1):
        assert frames[-1].positions_mm[index][2] == pytest.approx(0.0, abs=5.0)  # on the floor


def test_two_vehicles_side_by_side_at_a_safe_distance_do_not_collide():
    report, stderr, (p1, p2), frames = _fly_pair(0.5, (-0.1, -0.1), until_s=3.0)
    assert report["collisions"] == [] and "SITL COLLISION" not in stderr
    # the same plan on the same plant: they keep their 0.5 m all along
    assert report["min_separation_m"] == pytest.approx(0.5, abs=1e-3)
    for peer in (p1, p2):
        armed = armed_after_statustext(peer, "Mode: Offboard")
        assert armed and armed[-1]
    assert frames[-1].positions_mm[0][2] > 300.0  # still flying


def test_gs_sitl_passes_the_fleet_options_through():
    proc, fields = start_sitl_process(
        *("--vehicles", "3", "--bodies", "a,b,c", "--mavlink", "udp:127.0.0.1:0"),
        *("--mocap-port", "0", "--lockstep"),
        entry=("groundstation", "sitl"),
    )
    try:
        assert [(b, s) for b, _, s in _vehicles_field(fields["vehicles"])] == [
            ("a", 1),
            ("b", 2),
            ("c", 3),
        ]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(WAIT_S) == 0
        assert '"vehicles": 3' in proc.stdout()
    finally:
        proc.kill()


def test_vehicles_1_is_todays_ready_line():
    proc, fields = start_sitl_process(
        "--vehicles", "1", "--mavlink", "udp:127.0.0.1:0", "--mocap-port", "0", "--lockstep"
    )
    try:
        assert set(fields) == {"mavlink", "mocap", "profile", "clock", "seed"}
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(WAIT_S) == 0
        assert "FLEET REPORT" not in proc.stdout()
    finally:
        proc.kill()
