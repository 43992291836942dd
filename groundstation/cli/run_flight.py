"""``gs run``'s flight and its report, once the command (:mod:`groundstation.cli.run_command`)
has the configuration, the segment factory and the launched SITL."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from groundstation.config import StationConfig
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.scripts import AutoFlight, ManualFlight
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import FlightError, open_flight
from groundstation.flight.sitl_process import SitlError, SitlProcess, SitlRequest
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.logs.recorder import FlightLogError

STATUS_PERIOD_S = 0.25

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""What stops a ``gs run``: Ctrl-C and SIGTERM (the run's handler says what a first and
a second one do)."""


@contextlib.contextmanager
def stop_signals(handler: Callable[[int, object], None]) -> Iterator[None]:
    """``handler`` on :data:`STOP_SIGNALS` for the run, the previous handlers after it."""
    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def verdict(what: str, outcome: Outcome) -> int:
    """Print whether ``what`` (a flight, a fleet flight) completed and why; the exit code."""
    said = "completed" if outcome.completed else "NOT completed"
    print(f"gs run: {what} {said}: {outcome.reason}", file=sys.stderr)
    return 0 if outcome.completed else 1


def fly(
    args: argparse.Namespace,
    config: StationConfig,
    factory: SegmentFactory,
    request: SitlRequest | None,
    launched: SitlProcess | None,
) -> int:
    """Fly ``gs run``'s flight on the SITL ``launched`` for ``request`` (or, without a
    request, the configuration's vehicle), print its report; the exit code."""
    script = ManualFlight() if args.manual else AutoFlight(hover_s=config.flight.hover_s)
    interrupts = []

    def on_signal(signum: int, _frame: object) -> None:
        interrupts.append(signum)
        if len(interrupts) > 1:
            raise KeyboardInterrupt
        script.abort(f"{signal.Signals(signum).name} received")

    status = StatusLine(enabled=not args.quiet and sys.stderr.isatty())
    outcome: Outcome | None = None
    try:
        with (
            stop_signals(on_signal),
            open_flight(
                config,
                factory,
                StateEstimator(config.estimator),
                request,
                control_socket=args.control_socket,
                launched=launched,
            ) as flight,
        ):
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
        if outcome is not None:  # the flight ended; its log (a failed write) is not whole
            verdict("flight", outcome)
        return 1
    print_report(directory)
    return verdict("flight", outcome)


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
