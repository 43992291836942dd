"""The vehicle process's command line: ``python -m sitl`` and ``gs sitl``.

Options override the ``--config`` file. Once every socket is bound the process
prints one line to stdout and flushes it::

    SITL READY mavlink=udp:127.0.0.1:14550 mocap=127.0.0.1:22223 \
        profile=crazyflie clock=realtime:1 seed=0     (one line; clock=lockstep in lockstep,
                                                      clock=lockstep:HZ with --lockstep-control-hz)

(the real ports when 0 was asked for; several MAVLink URIs are comma-separated).
With ``--vehicle crazyflie`` the vehicle is a Crazyflie over CRTP/UDP instead
(:mod:`sitl.crazyflie`) and the line names its cflib URI::

    SITL READY crtp=udp://127.0.0.1:19850 mocap=127.0.0.1:22223 profile=crazyflie \
        clock=realtime:1 seed=0 vehicle=crazyflie

With ``--vehicles N`` (a fleet, :mod:`sitl.fleet`) the line goes on with every
vehicle's body, MAVLink URI and system id::

    SITL READY mavlink=udp:127.0.0.1:14550 mocap=127.0.0.1:22223 profile=crazyflie \
        clock=lockstep seed=0 vehicles=v1@udp:127.0.0.1:14550#1,v2@udp:127.0.0.1:14551#2

each collision is printed to stderr as it happens (``SITL COLLISION t=12.340 v1 v2
d=0.153``, simulation time in s, distance of the centres in m), and on exit one line to
stdout says what happened::

    SITL FLEET REPORT {"collisions": [{"t_s": 12.34, "bodies": ["v1", "v2"],
        "distance_m": 0.153}], "min_separation_m": 0.153, "vehicles": 2}   (one line)

SIGINT and SIGTERM end it cleanly with exit code 0; a bad option or file prints one
line naming it and exits with 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from sitl.config import (
    GLITCH_KINDS,
    THRUST_MODEL_NAMES,
    VEHICLE_TYPES,
    SitlConfig,
    SitlConfigError,
    load_config,
)
from sitl.dynamics import PlantUnavailableError
from sitl.event_loop import SimulationCore
from sitl.fleet_config import (
    DEFAULT_COLLISION_RADIUS_M,
    DEFAULT_SPACING_M,
    FleetConfig,
    fleet_config,
    parse_starts,
)
from sitl.profiles import PROFILES
from sitl.simulation import Simulation

if TYPE_CHECKING:
    from sitl.fleet_collisions import Collision


def _window(text: str) -> tuple[float, float]:
    try:
        start, length = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"mocap dropout {text!r}: expected START:DURATION in seconds"
        ) from None
    if start < 0 or length <= 0:
        raise argparse.ArgumentTypeError(f"mocap dropout {text!r}: needs START >= 0, DURATION > 0")
    return (start, length)


def _blackout(text: str) -> tuple[float, float]:
    try:
        return _window(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"MAVLink blackout {text!r}: expected START:DURATION in seconds, START >= 0, "
            "DURATION > 0"
        ) from None


def _glitch(text: str) -> tuple[float, float, str]:
    parts = text.split(":")
    try:
        start, length = float(parts[0]), float(parts[1])
        kind = parts[2]
    except (ValueError, IndexError):
        raise argparse.ArgumentTypeError(
            f"mocap glitch {text!r}: expected START:DURATION:KIND"
        ) from None
    if len(parts) != 3 or start < 0 or length <= 0 or kind not in GLITCH_KINDS:
        raise argparse.ArgumentTypeError(
            f"mocap glitch {text!r}: needs START >= 0, DURATION > 0, KIND one of "
            f"{', '.join(GLITCH_KINDS)}"
        )
    return (start, length, kind)


def _vector(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected N,E,D (three numbers)")
    return values  # type: ignore[return-value]


def _vehicle_faults(namespace: argparse.Namespace) -> dict[int, dict[str, Any]]:
    """The fault options given after each ``--fault-vehicle K``, by K (made on first use)."""
    faults = getattr(namespace, "vehicle_faults", None)
    if faults is None:
        faults = {}
        namespace.vehicle_faults = faults
    return faults


class _FaultVehicle(argparse.Action):
    """``--fault-vehicle K``: the fault options after it, up to the next one, are K's."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        namespace.fault_vehicle = [*(namespace.fault_vehicle or []), values]
        _vehicle_faults(namespace).setdefault(values, {})


class _Fault(argparse.Action):
    """A fault option: every vehicle's, or, after a ``--fault-vehicle K``, vehicle K's."""

    repeatable = False

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        scope = getattr(namespace, "fault_vehicle", None)
        target = vars(namespace) if not scope else _vehicle_faults(namespace)[scope[-1]]
        if self.repeatable:
            values = [*(target.get(self.dest) or []), values]
        target[self.dest] = values


class _RepeatableFault(_Fault):
    """A fault window option (``--mocap-dropout`` and the like): each use adds one."""

    repeatable = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the SITL's options to ``parser`` (shared by ``python -m sitl`` and ``gs sitl``)."""
    a = parser.add_argument
    a("--config", metavar="FILE", help="TOML configuration file (options below override it)")
    a(
        "--vehicle",
        choices=VEHICLE_TYPES,
        dest="vehicle_type",
        help="px4 (MAVLink, the default) or crazyflie (CRTP over UDP, for cflib)",
    )
    a(
        "--crtp-port",
        type=int,
        metavar="N",
        help="with --vehicle crazyflie: the CRTP UDP port on 127.0.0.1, cflib URI "
        "udp://127.0.0.1:N (default 19850; 0 = any free port)",
    )
    a(
        "--crtp-thrust-model",
        choices=THRUST_MODEL_NAMES,
        metavar="NAME",
        help="with --vehicle crazyflie: thrust command to force (default cf21)",
    )
    a(
        "--crtp-require-arming",
        action="store_true",
        default=None,
        help="with --vehicle crazyflie: no auto-arming (as a CF2.1 Brushless or a Bolt): "
        "the motors wait for cflib's supervisor.send_arming_request(True)",
    )
    a(
        "--profile",
        choices=sorted(PROFILES),
        help="vehicle profile (default: crazyflie; rotorpy needs the optional rotorpy package)",
    )
    a("--seed", type=int, help="seed of noise, gusts and faults (default 0)")
    a(
        "--lockstep",
        action="store_true",
        default=None,
        help="advance frame by frame, waiting for the setpoint that answers each mocap frame",
    )
    a(
        "--lockstep-timeout",
        type=float,
        metavar="S",
        help="wall-clock wait for a frame's setpoint in lockstep (default 0.5 s)",
    )
    a(
        "--lockstep-control-hz",
        type=float,
        metavar="HZ",
        help="in lockstep, wait for a setpoint only at the stream's first frame and the "
        "first frame at or after each control instant round(k * 1e6 / HZ) us after it "
        "(the station's control rate; the frames between stream without waiting; after "
        "a timeout every frame waits until one is answered); default: wait at every "
        "frame. Not with --vehicle crazyflie",
    )
    a("--speed", type=float, metavar="X", help="free-running speed, x real time (default 1)")
    a(
        "--mavlink",
        action="append",
        metavar="URI",
        help="udp:HOST:PORT (listen, reply to the sender; default udp:127.0.0.1:14550) or "
        "udpout:HOST:PORT (send to a listener, e.g. MAVSDK udpin://); repeatable; port 0 = "
        "any free port",
    )
    a(
        "--signing-key-file",
        metavar="FILE",
        help="MAVLink 2 signing key (64 hex digits or 32 raw bytes): sign all we send, accept "
        "only signed frames (default: no signing)",
    )
    a(
        "--signing-passphrase",
        metavar="TEXT",
        help="MAVLink 2 signing key as SHA-256 of TEXT (as MAVProxy); not with --signing-key-file",
    )
    a("--mocap-port", type=int, metavar="N", help="QTM RT port (default 22223; 0 = any free)")
    a("--mocap-host", metavar="HOST", help="QTM RT bind address (default 127.0.0.1)")
    a("--mocap-rate", type=float, metavar="HZ", help="mocap frame rate (default 100)")
    a("--mocap-body", metavar="NAME", help="the 6DOF body's name (default cf1)")
    a("--mocap-noise", action=_Fault, type=float, metavar="M", help="mocap position noise std, m")
    a(
        "--mocap-rot-noise",
        action=_Fault,
        type=float,
        metavar="RAD",
        help="mocap attitude noise std, rad",
    )
    a("--mocap-latency", action=_Fault, type=float, metavar="S", help="mocap pose age, s")
    a(
        "--mocap-dropout",
        action=_RepeatableFault,
        type=_window,
        metavar="START:DURATION",
        help="no mocap frames in this window of simulation time, s (repeatable)",
    )
    a(
        "--mocap-glitch",
        action=_RepeatableFault,
        type=_glitch,
        metavar="START:DURATION:KIND",
        help="bad poses in this window of simulation time: KIND nan (an untracked body) or "
        "jump (the position 0.5 m off, a marker swap) (repeatable)",
    )
    a(
        "--mavlink-loss",
        "--link-loss",
        dest="mavlink_loss",
        action=_Fault,
        type=float,
        metavar="P",
        help="vehicle link (MAVLink or CRTP) datagram loss probability",
    )
    a(
        "--mavlink-latency",
        "--link-latency",
        dest="mavlink_latency",
        action=_Fault,
        type=float,
        metavar="S",
        help="added one-way vehicle link latency, s",
    )
    a(
        "--mavlink-blackout",
        "--link-blackout",
        dest="mavlink_blackout",
        action=_RepeatableFault,
        type=_blackout,
        metavar="START:DURATION",
        help="every vehicle link datagram lost, both ways, in this window of simulation "
        "time, s (repeatable)",
    )
    a("--wind", action=_Fault, type=_vector, metavar="N,E,D", help="mean wind, m/s NED")
    a("--gust-std", action=_Fault, type=float, metavar="M_S", help="gust standard deviation, m/s")
    a("--battery-drain", action=_Fault, type=float, metavar="X", help="battery current multiplier")
    a("--battery-capacity", action=_Fault, type=float, metavar="MAH", help="battery capacity, mAh")
    a("--offboard-loss-timeout", type=float, metavar="S", help="COM_OF_LOSS_T, s (default 1)")
    a(
        "--failsafe-hold",
        type=float,
        metavar="S",
        help="after an offboard loss, hold level this long before landing, s (default 1)",
    )
    f = parser.add_argument_group(
        "fleet",
        "several PX4-like vehicles in this one process, on one clock and one mocap stream. "
        "Vehicle k (1..N) has MAVLink system id k, listens where --mavlink says with the "
        "port moved on by k-1 (0 stays a free port), has the seed SEED+k-1 and its own "
        "rigid body in the one QTM stream. In lockstep the world waits for every vehicle "
        "a station talks to. --vehicles 1 alone is the single vehicle; with any other "
        "fleet option it is a fleet of one (the fleet's ready line and report)",
    ).add_argument
    f(
        "--vehicles",
        type=int,
        metavar="N",
        help="simulate N vehicles (default 1); the ready line then lists them as "
        "vehicles=BODY@URI#SYSID,...",
    )
    f(
        "--spacing",
        type=float,
        metavar="M",
        help=f"vehicle k starts on the floor at x = (k-1) * M, y = 0 of the mocap's world, "
        f"from the single vehicle's start (default {DEFAULT_SPACING_M:g} m)",
    )
    f(
        "--starts",
        metavar="X,Y;X,Y;...",
        help="every vehicle's start on the floor instead, m in the mocap's world (z up, "
        "x north, y west), one X,Y per vehicle",
    )
    f(
        "--bodies",
        metavar="A,B,...",
        help="the rigid bodies' names, one per vehicle (default v1,...,vN; --mocap-body "
        "names the single vehicle's)",
    )
    f(
        "--collision-radius",
        type=float,
        metavar="M",
        help="every vehicle is a sphere of this radius: two closer than twice it, one of "
        "them airborne, collide, and both are disarmed and fall (default "
        f"{DEFAULT_COLLISION_RADIUS_M:g} m)",
    )
    f(
        "--fault-vehicle",
        type=int,
        action=_FaultVehicle,
        metavar="K",
        help="the fault options after it, up to the next --fault-vehicle, are vehicle K's "
        "alone (--mocap-dropout, --mocap-glitch, --mocap-noise, --mocap-rot-noise, "
        "--mocap-latency, --mavlink-loss, --mavlink-latency, --mavlink-blackout, --wind, "
        "--gust-std, --battery-drain, --battery-capacity); those before any --fault-vehicle "
        "are every vehicle's, and a window option (dropout, glitch, blackout) of K's adds "
        "to them. E.g. --fault-vehicle 2 --mocap-dropout 8:30 --fault-vehicle 3 "
        "--mavlink-loss 0.2",
    )
    a(
        "--exit-with-parent",
        action="store_true",
        help="end (as on SIGTERM) when the process that started this one is gone: for a "
        "SITL that is another program's child, so it never outlives it",
    )


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    """The configuration: the ``--config`` file (or defaults) with the options applied."""
    base = load_config(args.config) if args.config else SitlConfig()
    top = {
        "profile": args.profile,
        "seed": args.seed,
        "lockstep": args.lockstep,
        "lockstep_timeout_s": args.lockstep_timeout,
        "lockstep_control_hz": args.lockstep_control_hz,
        "speed": args.speed,
        "mavlink": tuple(args.mavlink) if args.mavlink else None,
        "signing_key_file": args.signing_key_file,
        "signing_passphrase": args.signing_passphrase,
        "vehicle_type": args.vehicle_type,
    }
    crazyflie = {
        "port": args.crtp_port,
        "thrust_model": args.crtp_thrust_model,
        "auto_arm": None if args.crtp_require_arming is None else False,
    }
    mocap = {
        "port": args.mocap_port,
        "host": args.mocap_host,
        "rate_hz": args.mocap_rate,
        "body": args.mocap_body,
        "noise_pos_m": args.mocap_noise,
        "noise_rot_rad": args.mocap_rot_noise,
        "latency_s": args.mocap_latency,
        "dropouts": tuple(args.mocap_dropout) if args.mocap_dropout else None,
        "glitches": tuple(args.mocap_glitch) if args.mocap_glitch else None,
    }
    faults = {
        "mavlink_loss": args.mavlink_loss,
        "mavlink_latency_s": args.mavlink_latency,
        "mavlink_blackouts": (tuple(args.mavlink_blackout) if args.mavlink_blackout else None),
        "wind_ned": args.wind,
        "gust_std": args.gust_std,
        "battery_drain": args.battery_drain,
        "battery_capacity_mah": args.battery_capacity,
    }
    vehicle = {
        "offboard_loss_timeout_s": args.offboard_loss_timeout,
        "failsafe_hold_s": args.failsafe_hold,
    }

    def given(d: dict) -> dict:
        return {k: v for k, v in d.items() if v is not None}

    try:
        return dataclasses.replace(
            base,
            **given(top),
            mocap=dataclasses.replace(base.mocap, **given(mocap)),
            faults=dataclasses.replace(base.faults, **given(faults)),
            vehicle=dataclasses.replace(base.vehicle, **given(vehicle)),
            crazyflie=dataclasses.replace(base.crazyflie, **given(crazyflie)),
        )
    except SitlConfigError:
        raise
    except ValueError as exc:
        raise SitlConfigError(str(exc)) from None


FAULT_OPTIONS = (
    "mocap_dropout",
    "mocap_glitch",
    "mocap_noise",
    "mocap_rot_noise",
    "mocap_latency",
    "mavlink_loss",
    "mavlink_latency",
    "mavlink_blackout",
    "wind",
    "gust_std",
    "battery_drain",
    "battery_capacity",
)
"""The options ``--fault-vehicle`` scopes (``argparse`` destinations)."""

REPEATABLE_FAULT_OPTIONS = ("mocap_dropout", "mocap_glitch", "mavlink_blackout")
"""Of those, the windows: a vehicle's own add to every vehicle's."""

FLEET_ONLY_OPTIONS = ("spacing", "starts", "bodies", "collision_radius", "fault_vehicle")
"""Options that make even ``--vehicles 1`` a fleet."""


def is_fleet(args: argparse.Namespace) -> bool:
    """Whether the options ask for a fleet (:mod:`sitl.fleet`) rather than one vehicle."""
    count = getattr(args, "vehicles", None)
    if count is not None and count != 1:
        return True
    return any(getattr(args, name, None) is not None for name in FLEET_ONLY_OPTIONS)


def fleet_config_from_args(args: argparse.Namespace) -> FleetConfig:
    """The fleet the options describe (:func:`sitl.fleet_config.fleet_config`)."""
    if args.mocap_body is not None:
        raise SitlConfigError("--mocap-body names the single vehicle's body: use --bodies")
    world = config_from_args(args)  # with the fault options every vehicle gets
    own = {}
    for k, options in (getattr(args, "vehicle_faults", None) or {}).items():
        if not options:
            raise SitlConfigError(f"--fault-vehicle {k}: no fault option follows it")
        merged = dict(vars(args))
        for dest, value in options.items():
            common = merged.get(dest) if dest in REPEATABLE_FAULT_OPTIONS else None
            merged[dest] = [*common, *value] if common else value
        own[k] = config_from_args(argparse.Namespace(**merged))
    return fleet_config(
        world,
        1 if args.vehicles is None else args.vehicles,
        spacing_m=DEFAULT_SPACING_M if args.spacing is None else args.spacing,
        starts_xy=None if args.starts is None else parse_starts(args.starts),
        bodies=None if args.bodies is None else args.bodies.split(","),
        collision_radius_m=(
            DEFAULT_COLLISION_RADIUS_M if args.collision_radius is None else args.collision_radius
        ),
        own=own,
    )


def print_collision(collision: Collision) -> None:
    """``SITL COLLISION t=12.340 v1 v2 d=0.153`` on stderr, as it happens."""
    a, b = collision.bodies
    print(
        f"SITL COLLISION t={collision.t_s:.3f} {a} {b} d={collision.distance_m:.3f}",
        file=sys.stderr,
        flush=True,
    )


def make_simulation(config: SitlConfig) -> SimulationCore:
    """The simulation of ``config.vehicle_type`` (its sockets bound)."""
    if config.vehicle_type == "crazyflie":
        from sitl.crazyflie.simulation import CrazyflieSimulation

        return CrazyflieSimulation(config)
    return Simulation(config)


def run_from_args(args: argparse.Namespace) -> int:
    """Run the vehicle until SIGINT/SIGTERM; raises :class:`SitlConfigError` on bad input."""
    fleet = is_fleet(args)
    try:
        if fleet:
            from sitl.fleet import FleetSimulation  # a single vehicle needs none of it

            sim = FleetSimulation(fleet_config_from_args(args), on_collision=print_collision)
        else:
            sim = make_simulation(config_from_args(args))
    except (OSError, PlantUnavailableError) as exc:
        raise SitlConfigError(str(exc)) from None
    previous = {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: sim.stop())
        if getattr(args, "exit_with_parent", False):
            _watch_parent(sim.stop)
        print(sim.ready_line(), flush=True)
        sim.run()
        if fleet:
            print(f"SITL FLEET REPORT {json.dumps(sim.report())}", flush=True)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        sim.close()
    return 0


def _watch_parent(stop: Callable[[], None], period_s: float = 0.5) -> None:
    """Call ``stop`` once the parent process is gone (this process is re-parented)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period_s)  # a watchdog's poll, not pacing of the simulation
        stop()

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


DESCRIPTION = (
    "A simulated PX4-like quadcopter over MAVLink/UDP (or a Crazyflie over CRTP/UDP) with "
    "an emulated Qualisys QTM RT mocap stream."
)


def build_parser(prog: str = "python -m sitl") -> argparse.ArgumentParser:
    """The SITL's parser (``python -m sitl``'s, and ``gs sitl``'s with ``prog="gs sitl"``)."""
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    add_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sitl``; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return run_from_args(args)
    except SitlConfigError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
