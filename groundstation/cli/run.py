"""``gs run``: fly a whole flight (connect, arm, take off, track, land) and report it."""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import time
import tomllib
from pathlib import Path

from controllers.errors import ControllersError
from groundstation.config import ConfigError, StationConfig, load_config
from groundstation.errors import UsageError
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.realtime import RealtimePriorityError, set_realtime_priority
from groundstation.flight.scripts import AutoFlight, ManualFlight
from groundstation.flight.segments import SegmentError, SegmentFactory
from groundstation.flight.session import FlightError, SitlRequest, open_flight
from groundstation.flight.sitl_process import SitlError
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.logs.recorder import FlightLogError
from links.crazyflie.thrust import CRAZYFLIE_21
from sitl.dynamics import PROFILES

STATUS_PERIOD_S = 0.25


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "run",
        help="fly a flight: take off, track the reference with the MPC, land, report",
        description=(
            "Fly the whole sequence: connect, wait for a healthy link and mocap, arm, take "
            "off to the reference's start, hover, track it, hover, land, disarm, then print "
            "the report. With --sitl the bundled simulated vehicle is started on free "
            "loopback ports and stopped at the end; without it, the configuration's link "
            "and mocap are used (a real vehicle). Ctrl-C lands first, then exits. Exit code "
            "0 on a completed flight, 1 otherwise (the reason is printed), 2 on bad input."
        ),
    )
    parser.add_argument("--sitl", action="store_true", help="fly the bundled SITL vehicle")
    parser.add_argument(
        "--fleet",
        metavar="FILE",
        help="fly every vehicle of a fleet file (a TOML with one [[vehicle]] table per "
        "vehicle; the shared sections are their defaults) headless in this one process, "
        "take-offs staggered, separation kept by [fleet]; prints a report per vehicle and "
        "the fleet's summary. With --sitl the fleet SITL (python -m sitl --vehicles N) is "
        "flown; --lockstep, --profile, --seed, --sitl-option, --log-dir and --quiet apply. "
        "A first Ctrl-C lands every vehicle, a second is the fleet e-stop (kills them all). "
        "--control-socket serves the fleet's (gs tui --attach shows the fleet table) and "
        "--manual flies every vehicle by the operator's commands on it",
    )
    parser.add_argument("--config", metavar="FILE", help="TOML configuration (gs config)")
    parser.add_argument("--ref", help="reference: ref1..ref4 or a way-point file")
    parser.add_argument(
        "--controller",
        choices=("fbmpc", "pwampc", "geometric"),
        help="the controller: fbmpc, pwampc, or geometric (the cascaded PID baseline)",
    )
    parser.add_argument(
        "--set",
        dest="constraint_set",
        choices=("sv", "pv", "bv", "inscribed", "yaw"),
        help="FB-MPC's set (default: yaw, the best sound set; sv is the paper's S_v)",
    )
    parser.add_argument("--backend", choices=("daqp", "osqp"), help="QP backend")
    parser.add_argument(
        "--vehicle",
        choices=("px4", "crazyflie"),
        help="px4: a PX4-like autopilot over MAVLink (the default); crazyflie: the paper's "
        "Crazyflie 2.1 through cflib (with --sitl the SITL is one too). crazyflie sets "
        "[link].backend and, unless the configuration sets it, [vehicle].thrust_max to what "
        "a Crazyflie 2.1 produces",
    )
    parser.add_argument(
        "--link-backend",
        choices=("pymavlink", "mavsdk", "crazyflie"),
        help="vehicle link implementation",
    )
    parser.add_argument(
        "--no-offset-free",
        action="store_true",
        help="do not compensate the estimated disturbance (the paper's MPC)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="with --sitl: step the simulation with the station (deterministic; tests, "
        "batch): the SITL waits for the station's answer at each control instant's mocap "
        "frame and streams the frames between (a Crazyflie waits at every frame)",
    )
    parser.add_argument(
        "--lockstep-every-frame",
        action="store_true",
        help="with --lockstep: have the SITL wait for an answer at every mocap frame (the "
        "contract before --lockstep-control-hz; slower, for comparisons)",
    )
    parser.add_argument(
        "--profile",
        choices=tuple(PROFILES),
        default="crazyflie",
        help="with --sitl: the simulated vehicle (default: crazyflie; rotorpy needs the "
        "optional rotorpy package)",
    )
    parser.add_argument("--seed", type=int, default=0, help="with --sitl: noise seed")
    parser.add_argument(
        "--sitl-option",
        action="append",
        default=[],
        metavar="OPT",
        help="extra option for the SITL, e.g. --sitl-option=--mavlink-loss=0.2",
    )
    parser.add_argument("--log-dir", help="where the flight is recorded (default: flights)")
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument(
        "--control-socket",
        default="auto",
        metavar="PATH",
        help="serve the control socket (gs tui --attach) here; 'off' for none (default: "
        "a per-run path under $XDG_RUNTIME_DIR or /tmp, printed at start)",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        metavar="N",
        help="run the station (its loop, receivers and log writers, and a --sitl child) "
        "under the real-time policy SCHED_FIFO at priority N (1..99 on Linux), ahead of "
        "every ordinary process; needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least N "
        "(ulimit -r), and fails with the reason and the fix when the OS refuses "
        "(default: the ordinary policy)",
    )
    parser.add_argument(
        "--manual",
        action="store_true",
        help="fly no script: wait for the operator's commands on the control socket "
        "(gs tui); the run ends once landed and disarmed after flying, on kill, or on Ctrl-C",
    )
    parser.set_defaults(handler=run)


def _configure(args: argparse.Namespace) -> StationConfig:
    try:
        config = load_config(args.config)
        if args.ref:
            config = config.replace("reference", name=args.ref)
        changes = {
            "name": args.controller,
            "set": args.constraint_set,
            "backend": args.backend,
            "offset_free": False if args.no_offset_free else None,
        }
        changes = {k: v for k, v in changes.items() if v is not None}
        if changes:
            config = config.replace("controller", **changes)
        if args.vehicle == "crazyflie":
            if args.link_backend not in (None, "crazyflie"):
                raise UsageError(
                    "--vehicle crazyflie flies through cflib, not "
                    f"--link-backend {args.link_backend}"
                )
            config = config.replace("link", backend="crazyflie")
        elif args.link_backend:
            config = config.replace("link", backend=args.link_backend)
        if config.link.backend == "crazyflie" and not _sets(args.config, "vehicle", "thrust_max"):
            config = config.replace("vehicle", thrust_max=CRAZYFLIE_21.thrust_max_m_s2)
        if args.log_dir:
            config = config.replace("log", dir=args.log_dir)
        return dataclasses.replace(config)  # re-validates the cross-section rules
    except ConfigError as exc:
        raise UsageError(str(exc)) from exc


def _sets(path: str | None, section: str, key: str) -> bool:
    """Whether the configuration file at ``path`` sets ``[section].key`` itself."""
    if path is None:
        return False
    with open(path, "rb") as file:  # load_config read it a moment ago: it parses
        return key in tomllib.load(file).get(section, {})


def _sitl_request(args: argparse.Namespace) -> SitlRequest | None:
    if not args.sitl:
        if args.lockstep:
            raise FlightError("--lockstep needs --sitl: only the SITL steps with the station")
        return None
    if args.lockstep_every_frame and not args.lockstep:
        raise FlightError("--lockstep-every-frame needs --lockstep")
    return SitlRequest(
        args.profile,
        args.seed,
        args.lockstep,
        lockstep_every_frame=args.lockstep_every_frame,
        extra_options=tuple(args.sitl_option),
    )


def take_rt_priority(args: argparse.Namespace) -> bool:
    """``--rt-priority``: the real-time policy for this thread and those it starts; False
    (the reason printed) when the operating system refuses it.

    Raises
    ------
    UsageError
        A priority outside the system's range.
    """
    if args.rt_priority is None:
        return True
    try:
        set_realtime_priority(args.rt_priority)
    except ValueError as exc:
        raise UsageError(f"--rt-priority: {exc}") from exc
    except RealtimePriorityError as exc:
        print(f"gs run: error: --rt-priority: {exc}", file=sys.stderr)
        return False
    return True


def run(args: argparse.Namespace) -> int:
    if not take_rt_priority(args):
        return 1
    if args.fleet:
        from groundstation.cli.fleet_run import run_fleet

        return run_fleet(args)
    config = _configure(args)
    try:
        factory = SegmentFactory.for_config(config)
    except (ControllersError, SegmentError) as exc:
        raise UsageError(f"cannot fly: {exc}") from exc

    script = ManualFlight() if args.manual else AutoFlight(hover_s=config.flight.hover_s)
    interrupts = []

    def on_signal(signum: int, _frame: object) -> None:
        interrupts.append(signum)
        if len(interrupts) > 1:
            raise KeyboardInterrupt
        script.abort(f"{signal.Signals(signum).name} received")

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    status = StatusLine(enabled=not args.quiet and sys.stderr.isatty())
    try:
        with open_flight(
            config,
            factory,
            StateEstimator(config.estimator),
            _sitl_request(args),
            control_socket=args.control_socket,
        ) as flight:
            print(f"gs run: flight log {flight.recorder.directory}", file=sys.stderr)
            if flight.control is not None:
                print(f"gs run: control socket {flight.control.path}", file=sys.stderr)

            def step(snap: Snapshot) -> object:
                if flight.control is not None:
                    flight.control.observe(snap)
                status.show(snap)
                if flight.sitl is not None and not flight.sitl.alive():
                    return Outcome(
                        False, f"the SITL exited (code {flight.sitl.process.returncode})"
                    )
                return script(snap)

            outcome = flight.runtime.run(step)
            status.close()
            if not outcome.completed and flight.sitl is not None and not flight.sitl.alive():
                outcome = Outcome(
                    False,
                    f"{outcome.reason}; the SITL exited (code {flight.sitl.process.returncode})",
                )
            flight.finish(outcome)
            directory = flight.recorder.directory
    except (FlightError, SitlError, FlightLogError) as exc:
        status.close()
        print(f"gs run: error: {exc}", file=sys.stderr)
        return 1
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print_report(directory)
    verdict = "completed" if outcome.completed else "NOT completed"
    print(f"gs run: flight {verdict}: {outcome.reason}", file=sys.stderr)
    return 0 if outcome.completed else 1


def print_report(directory: Path) -> None:
    """The flight's report (``gs report``), on standard output."""
    from groundstation.logs.reader import read_flight_log
    from groundstation.logs.report import compute_report, format_report

    try:
        print(format_report(compute_report(read_flight_log(directory))))
    except (FlightLogError, OSError, ValueError) as exc:
        print(f"gs run: no report from {directory}: {exc}", file=sys.stderr)


class StatusLine:
    """A one-line live status on a terminal, redrawn a few times a second."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._last = 0.0
        self._drawn = False

    def show(self, snap: Snapshot) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < STATUS_PERIOD_S:
            return
        self._last = now
        tel = snap.telemetry
        err = snap.error_m
        pose = "-" if snap.pose_age_s is None else f"{1e3 * snap.pose_age_s:.0f}ms"
        line = (
            f"t {snap.t_s:7.2f}  {snap.phase.value:<9} {tel.mode:<9} "
            f"err {'-' if math.isnan(err) else f'{1e3 * err:6.1f}mm'}  "
            f"solve {1e6 * snap.solve_time_median_s:5.0f}us  "
            f"link {'ok' if tel.connected else 'LOST'}  pose {pose}  "
            f"fb {snap.fallbacks} ref {snap.setpoints_refused}"
        )
        sys.stderr.write("\r" + line[:150].ljust(150))
        sys.stderr.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            sys.stderr.write("\n")
            self._drawn = False
