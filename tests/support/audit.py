"""Suite-wide audits, a pytest plugin: no bad setpoint crossed a boundary, no socket bound
off loopback. ``tests/conftest.py`` registers it (``pytest_plugins``) for every test.

Boundary audit (the station's safety rule: no setpoint outside ``U`` and no NaN ever leaves the
process). Two independent counters are read around every test:

- the station's, :func:`links.vehicle.boundary_counts` (every ``check_setpoint``, i.e.
  every setpoint either backend was asked to send: checked, refused as not finite,
  refused as outside ``U``);
- the vehicle's, :func:`sitl.boundary.witnessed` (every ``SET_ATTITUDE_TARGET`` a SITL
  received: not finite, thrust outside ``[0, 1]``, quaternion not of unit norm).

Each test runs with ``GS_BOUNDARY_TALLY_DIR`` pointing at a directory of its own, so
the processes it starts (``gs run``, ``python -m sitl``, the SITL ``gs run`` starts)
inherit it and write their counts there at exit. It is set by a hook around the whole
test protocol rather than by the fixture, so that processes a session- or
module-scoped fixture starts while setting up for a test (the reliability fleet) report
to that test too. After the test, the fixture adds the in-process deltas to every file
in the directory and fails the test when the station refused any setpoint as not
finite or outside ``U`` (something upstream produced it: the supervisor or the
controller failed to keep it inside), or a SITL received an invalid one -- unless the
test is marked ``@pytest.mark.bad_setpoints("why")``: it offers bad setpoints to a
link, or plays an intruder or fuzzer against a SITL, on purpose. Files written after
their test's teardown (a process a module-scoped fixture stops later) are swept at the
end of the session; an invalid count there fails the session.

A process killed by SIGKILL writes nothing (``atexit`` does not run): that is accepted.
Those flights (:mod:`tests.reliability.test_station_sigkill`) are checked from their
flight logs by :func:`tests.reliability.flights.assert_setpoints_safe` instead.

The audit cannot quietly become vacuous: the session fails when a test that flies the
station (its module uses ``links`` or ``groundstation``, and a SITL received setpoints
in it) ran while the station reported no setpoint checked at all. A run of unrelated
tests (``tests/controllers``, or the SITL's own tests with a raw MAVLink peer) needs
none.

Bind audit (every socket binds to loopback unless configured otherwise): for the
session, ``socket.socket.bind`` is wrapped to record the address each socket of the
test process actually got, and ``sendto``/``connect`` to record where the kernel put a
socket that was never bound (an unbound UDP sender lands on ``0.0.0.0`` and then
receives from every interface). A test whose inet socket ended up off loopback fails,
unless marked ``@pytest.mark.binds_non_loopback("why")``. AF_UNIX is not audited.
Child processes are audited from outside by :mod:`tests.reliability.test_socket_audit`.

Under pytest-xdist (``make test`` runs ``-n``) every worker audits the tests it runs and
fails them as above; at its end it sends its :class:`AuditTotals` to the controller
(``workeroutput``), which adds them up, applies the vacuity check to the sum, and prints
the lines a serial run prints. A worker keeps its dumps inside the controller's
directory, which the controller keeps when any audit failed. A worker that ends without
sending its totals (it crashed) fails the session.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import os
import shutil
import socket
import sys
import tempfile
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from links.vehicle import BOUNDARY_TALLY_DIR_ENV, BoundaryCounts, boundary_counts
from sitl.boundary import WitnessCounts, witnessed

INET_FAMILIES = (socket.AF_INET, socket.AF_INET6)
FLYING_PACKAGES = ("links", "groundstation")
WORKER_ROOT_KEY = "boundary_audit_root"
"""``workerinput`` key: the controller's dump directory, where a worker makes its own."""
WORKER_OUTPUT_KEY = "boundary_audit"
"""``workeroutput`` key: a worker's :class:`AuditTotals`, as a dict."""
WORKER_ENV_KEY = "boundary_audit_previous_env"
"""``workerinput`` key: the tally directory the controller found in its environment."""


def is_loopback(host: str) -> bool:
    """Whether a socket address's host is a loopback address (``''`` and ``0.0.0.0`` are not)."""
    try:
        address = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return False
    mapped = getattr(address, "ipv4_mapped", None)
    return address.is_loopback or (mapped is not None and mapped.is_loopback)


@dataclass(frozen=True)
class BindRecord:
    """One inet socket of the test process and where it ended up bound."""

    how: str
    """``bind``, or ``sendto``/``connect`` for a socket the kernel bound implicitly."""
    requested: object
    local: tuple
    where: str
    """The caller's ``file:line``."""

    @property
    def loopback(self) -> bool:
        return is_loopback(str(self.local[0]))

    def __str__(self) -> str:
        return f"{self.how}({self.requested!r}) -> {self.local!r} at {self.where}"


@dataclass
class ChildReport:
    """One dump file a child process wrote."""

    path: Path
    entry: dict

    @property
    def station(self) -> BoundaryCounts:
        e = self.entry
        if e.get("role") != "station":
            return BoundaryCounts()
        return BoundaryCounts(e["checked"], e["refused_non_finite"], e["refused_outside_u"])

    @property
    def sitl(self) -> WitnessCounts:
        e = self.entry
        if e.get("role") != "sitl":
            return WitnessCounts()
        return WitnessCounts(
            e["received"], e["non_finite"], e["thrust_out_of_range"], e["not_unit_quaternion"]
        )

    def __str__(self) -> str:
        argv = " ".join(str(a) for a in self.entry.get("argv", []))[:160]
        return f"{self.path.name} ({argv})"


def add_station(a: BoundaryCounts, b: BoundaryCounts) -> BoundaryCounts:
    return BoundaryCounts(
        a.checked + b.checked,
        a.refused_non_finite + b.refused_non_finite,
        a.refused_outside_u + b.refused_outside_u,
    )


def add_sitl(a: WitnessCounts, b: WitnessCounts) -> WitnessCounts:
    return WitnessCounts(
        a.received + b.received,
        a.non_finite + b.non_finite,
        a.thrust_out_of_range + b.thrust_out_of_range,
        a.not_unit_quaternion + b.not_unit_quaternion,
    )


def station_refused(c: BoundaryCounts) -> int:
    return c.refused_non_finite + c.refused_outside_u


@dataclass(frozen=True)
class Span:
    """Where one test's audit starts: its dump directory and the counts at its start."""

    directory: Path
    station: BoundaryCounts
    sitl: WitnessCounts
    binds: int


@dataclass
class AuditedTest:
    """What the boundary audit found for one test (or outside every test)."""

    nodeid: str
    exempt: bool
    flies: bool
    in_station: BoundaryCounts = BoundaryCounts()
    in_sitl: WitnessCounts = WitnessCounts()
    station: BoundaryCounts = BoundaryCounts()
    sitl: WitnessCounts = WitnessCounts()
    reports: list[ChildReport] = field(default_factory=list)

    def add(self, report: ChildReport) -> None:
        self.reports.append(report)
        self.station = add_station(self.station, report.station)
        self.sitl = add_sitl(self.sitl, report.sitl)


@dataclass
class SessionAudit:
    """The audits' state for one session (kept in ``config.stash``, not in a global)."""

    root: Path
    previous_env: str | None
    outside: AuditedTest
    start_station: BoundaryCounts
    start_sitl: WitnessCounts
    binds: list[BindRecord] = field(default_factory=list)
    covered_binds: list[range] = field(default_factory=list)
    tests: dict[Path, AuditedTest] = field(default_factory=dict)
    read: set[Path] = field(default_factory=set)
    restore: list[Callable[[], None]] = field(default_factory=list)
    summary: list[str] = field(default_factory=list)
    spans: int = 0
    exempt_binds: int = 0
    failed: bool = False
    owns_root: bool = True
    """False in an xdist worker: its root is inside the controller's, which removes it."""
    workers: list[AuditTotals] = field(default_factory=list)
    """The finished xdist workers' totals (on the controller)."""
    worker_failures: list[str] = field(default_factory=list)
    """Workers that ended without sending their totals (on the controller)."""

    @property
    def session_dir(self) -> Path:
        return self.root / "session"

    def new_span(self) -> Span:
        self.spans += 1
        directory = self.root / f"test-{self.spans:05d}"
        directory.mkdir()
        return Span(directory, boundary_counts(), witnessed(), len(self.binds))

    def read_reports(self, directory: Path) -> list[ChildReport]:
        """The dumps in ``directory`` not read before (a half-written one is skipped)."""
        out = []
        for path in sorted(directory.glob("*.json")):
            if path in self.read:
                continue
            self.read.add(path)
            try:
                out.append(ChildReport(path, json.loads(path.read_text())))
            except (OSError, ValueError) as exc:
                out.append(ChildReport(path, {"role": "unreadable", "error": str(exc)}))
        return out


@dataclass
class AuditTotals:
    """One process's audit in numbers: what the summary lines say, and its failures.

    Plain data, so that under pytest-xdist each worker sends its own to the controller
    (``workeroutput``), which adds them up and prints the lines a serial run prints.
    """

    checked: int = 0
    """Setpoints the station checked."""
    tests_checking: int = 0
    """Tests in which the station checked any setpoint."""
    children: int = 0
    """Child processes that reported counts."""
    refused: int = 0
    """Setpoints the station refused outside the marked tests."""
    marked: int = 0
    """Tests marked ``bad_setpoints``."""
    received: int = 0
    """Setpoints the SITLs received."""
    invalid: int = 0
    """Invalid setpoints the SITLs received outside the marked tests."""
    binds: int = 0
    """Inet sockets bound in the test process."""
    off_loopback: int = 0
    """Those bound off loopback."""
    exempt_binds: int = 0
    """Those in tests marked ``binds_non_loopback``."""
    flying: int = 0
    """Unmarked tests that flew the station (a SITL received setpoints in them)."""
    flying_example: str = ""
    """The first of them, by node id."""
    failures: list[str] = field(default_factory=list)
    """What fails the session (late dumps, counts between tests, stray binds)."""
    failed: bool = False
    """Whether any test or the session failed an audit (its dumps are kept)."""

    def __add__(self, other: AuditTotals) -> AuditTotals:
        counts = {
            f.name: getattr(self, f.name) + getattr(other, f.name)
            for f in dataclasses.fields(self)
            if f.type in ("int", int)
        }
        return AuditTotals(
            **counts,
            flying_example=self.flying_example or other.flying_example,
            failures=[*self.failures, *other.failures],
            failed=self.failed or other.failed,
        )

    def lines(self) -> list[str]:
        """The summary lines (the counts; the failures are the caller's)."""
        return [
            f"boundary audit: {self.checked} setpoints checked by the station in "
            f"{self.tests_checking} tests ({self.children} child processes reported), "
            f"{self.refused} refused outside the {self.marked} marked tests; SITLs received "
            f"{self.received} setpoints, {self.invalid} invalid outside marked tests",
            f"bind audit: {self.binds} inet sockets bound in the test process, "
            f"{self.off_loopback} off loopback ({self.exempt_binds} in tests marked "
            "binds_non_loopback)",
        ]


AUDIT = pytest.StashKey[SessionAudit]()
SPAN = pytest.StashKey[Span]()


# -- the bind audit's hooks ---------------------------------------------------------------


def _caller() -> str:
    frame = sys._getframe(2)
    while frame is not None and frame.f_code.co_filename in (__file__, socket.__file__):
        frame = frame.f_back
    if frame is None:
        return "?"
    return f"{frame.f_code.co_filename}:{frame.f_lineno}"


def install_socket_hooks(audit: SessionAudit) -> None:
    """Wrap ``socket.socket``'s bind, sendto and connect for the session."""
    seen: weakref.WeakSet[socket.socket] = weakref.WeakSet()
    cls = socket.socket

    def note(sock: socket.socket, how: str, requested: object) -> None:
        seen.add(sock)
        try:
            local = sock.getsockname()
        except OSError:  # closed meanwhile: nothing bound to audit
            return
        if isinstance(local, tuple):
            audit.binds.append(BindRecord(how, requested, local, _caller()))

    originals = {name: cls.__dict__.get(name) for name in ("bind", "sendto", "connect")}
    base_bind, base_sendto, base_connect = cls.bind, cls.sendto, cls.connect

    def bind(self: socket.socket, address: object) -> None:
        base_bind(self, address)
        if self.family in INET_FAMILIES:
            note(self, "bind", address)

    def sendto(self: socket.socket, *args: object) -> int:
        sent = base_sendto(self, *args)
        if self.family in INET_FAMILIES and self not in seen:
            note(self, "sendto", args[-1])
        return sent

    def connect(self: socket.socket, address: object) -> None:
        try:
            base_connect(self, address)
        finally:  # a non-blocking connect raises, yet is bound from here on
            if self.family in INET_FAMILIES and self not in seen:
                note(self, "connect", address)

    cls.bind, cls.sendto, cls.connect = bind, sendto, connect

    def restore() -> None:
        for name, original in originals.items():
            if original is None:
                delattr(cls, name)
            else:
                setattr(cls, name, original)

    audit.restore.append(restore)


# -- session ----------------------------------------------------------------------------


def pytest_configure(config: pytest.Config) -> None:
    workerinput = getattr(config, "workerinput", {})
    parent = workerinput.get(WORKER_ROOT_KEY)
    root = Path(tempfile.mkdtemp(prefix="gs-boundary-audit-", dir=parent))
    # a worker inherits the controller's session directory in its environment: it
    # restores what the controller found instead, lest its own counts, dumped at exit
    # (atexit), land in the controller's directory after the controller read it
    previous = workerinput.get(WORKER_ENV_KEY, os.environ.get(BOUNDARY_TALLY_DIR_ENV))
    audit = SessionAudit(
        root=root,
        owns_root=parent is None,
        previous_env=previous,
        outside=AuditedTest("(outside any test)", exempt=False, flies=False),
        start_station=boundary_counts(),
        start_sitl=witnessed(),
    )
    audit.session_dir.mkdir()
    os.environ[BOUNDARY_TALLY_DIR_ENV] = str(audit.session_dir)
    install_socket_hooks(audit)
    config.stash[AUDIT] = audit


def pytest_unconfigure(config: pytest.Config) -> None:
    audit = config.stash.get(AUDIT, None)
    if audit is None:
        return
    for restore in audit.restore:
        restore()
    if audit.previous_env is None:
        os.environ.pop(BOUNDARY_TALLY_DIR_ENV, None)
    else:
        os.environ[BOUNDARY_TALLY_DIR_ENV] = audit.previous_env
    if audit.owns_root and not audit.failed:
        shutil.rmtree(audit.root, ignore_errors=True)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    # Around the whole protocol, so that what a module- or session-scoped fixture does
    # while setting up for this test (start a SITL, fly the fleet) is this test's.
    audit = item.config.stash[AUDIT]
    item.stash[SPAN] = span = audit.new_span()
    os.environ[BOUNDARY_TALLY_DIR_ENV] = str(span.directory)
    try:
        yield
    finally:
        os.environ[BOUNDARY_TALLY_DIR_ENV] = str(audit.session_dir)


def _uses_station(item: pytest.Item) -> bool:
    module = getattr(item, "module", None)
    if module is None:
        return False
    for value in vars(module).values():
        name = getattr(value, "__module__", None) or getattr(value, "__name__", None)
        if isinstance(name, str) and name.split(".", 1)[0] in FLYING_PACKAGES:
            return True
    return False


def _marked(item: pytest.Item, name: str) -> bool:
    marker = item.get_closest_marker(name)
    if marker is None:
        return False
    why = marker.args[0] if marker.args else marker.kwargs.get("why")
    assert isinstance(why, str) and why.strip(), (
        f"@pytest.mark.{name} needs the reason: @pytest.mark.{name}('why')"
    )
    return True


def _setpoint_problem(station: BoundaryCounts, sitl: WitnessCounts, where: str) -> str:
    return (
        f"boundary audit: the station refused {station.refused_non_finite} non-finite and "
        f"{station.refused_outside_u} outside-U setpoint(s) of {station.checked} checked; "
        f"SITLs received {sitl.invalid} invalid of {sitl.received} ({sitl.non_finite} "
        f"non-finite, {sitl.thrust_out_of_range} thrust outside [0, 1], "
        f"{sitl.not_unit_quaternion} not a unit quaternion); {where}"
    )


@pytest.fixture(autouse=True)
def boundary_and_bind_audit(request: pytest.FixtureRequest) -> Iterator[None]:
    """Fail the test if a bad setpoint crossed a boundary or a socket bound off loopback."""
    item = request.node
    audit = request.config.stash[AUDIT]
    exempt_setpoints = _marked(item, "bad_setpoints")
    exempt_binds = _marked(item, "binds_non_loopback")
    span = item.stash.get(SPAN, None)
    if span is None:  # the protocol hook did not run (another plugin's protocol)
        item.stash[SPAN] = span = audit.new_span()
        os.environ[BOUNDARY_TALLY_DIR_ENV] = str(span.directory)
    yield
    record = AuditedTest(item.nodeid, exempt_setpoints, _uses_station(item))
    record.in_station = boundary_counts().since(span.station)
    record.in_sitl = witnessed().since(span.sitl)
    record.station, record.sitl = record.in_station, record.in_sitl
    for report in audit.read_reports(span.directory):
        record.add(report)
    audit.tests[span.directory] = record
    binds = range(span.binds, len(audit.binds))
    audit.covered_binds.append(binds)

    problems = []
    unreadable = [r.path.name for r in record.reports if r.entry.get("role") == "unreadable"]
    if unreadable:
        problems.append(f"boundary audit: unreadable dumps {', '.join(unreadable)}")
    if not exempt_setpoints and (station_refused(record.station) or record.sitl.invalid):
        bad = [str(r) for r in record.reports if station_refused(r.station) or r.sitl.invalid]
        where = f"reported by {', '.join(bad)}" if bad else "in the test process"
        problems.append(
            _setpoint_problem(record.station, record.sitl, where)
            + ". Mark the test @pytest.mark.bad_setpoints('why') only if it sends them on "
            "purpose."
        )
    off_loopback = [audit.binds[i] for i in binds if not audit.binds[i].loopback]
    if exempt_binds:
        audit.exempt_binds += len(off_loopback)
    elif off_loopback:
        problems.append(
            "bind audit: inet socket(s) bound off loopback: "
            + "; ".join(str(b) for b in off_loopback)
        )
    if problems:
        audit.failed = True
        pytest.fail("\n".join(problems), pytrace=False)


def _late_reports(audit: SessionAudit) -> list[str]:
    """Fold the dumps written after their test's teardown into it; the bad ones, named."""
    bad = []
    records = [(audit.session_dir, audit.outside), *audit.tests.items()]
    for directory, record in records:
        late = audit.read_reports(directory)
        for report in late:
            record.add(report)
        station, sitl = BoundaryCounts(), WitnessCounts()
        for report in late:
            station, sitl = add_station(station, report.station), add_sitl(sitl, report.sitl)
        unreadable = any(r.entry.get("role") == "unreadable" for r in late)
        if unreadable or (not record.exempt and (station_refused(station) or sitl.invalid)):
            names = ", ".join(str(r) for r in late)
            bad.append(_setpoint_problem(station, sitl, f"{record.nodeid}, late: {names}"))
    return bad


def _session_totals(audit: SessionAudit) -> AuditTotals:
    """This process's audit in numbers, with what fails its session (all but the
    vacuity check, which is on the totals of every process of the run)."""
    failures = _late_reports(audit)
    tests = list(audit.tests.values())
    # in-process counts outside every test's span (a module fixture's teardown)
    outside = audit.outside
    in_station = boundary_counts().since(audit.start_station)
    in_sitl = witnessed().since(audit.start_sitl)
    for t in tests:
        in_station, in_sitl = in_station.since(t.in_station), in_sitl.since(t.in_sitl)
    outside.station = add_station(outside.station, in_station)
    outside.sitl = add_sitl(outside.sitl, in_sitl)
    if station_refused(in_station) or in_sitl.invalid:
        failures.append(
            _setpoint_problem(in_station, in_sitl, "in the test process, between tests")
        )
    covered = {i for r in audit.covered_binds for i in r}
    stray = [b for i, b in enumerate(audit.binds) if i not in covered and not b.loopback]
    if stray:
        failures.append(
            "bind audit: inet socket(s) bound off loopback between tests: "
            + "; ".join(map(str, stray))
        )

    everything = [*tests, outside]
    station, sitl = BoundaryCounts(), WitnessCounts()
    for t in everything:
        station, sitl = add_station(station, t.station), add_sitl(sitl, t.sitl)
    unmarked = [t for t in everything if not t.exempt]
    flying = [t.nodeid for t in tests if t.flies and not t.exempt and t.sitl.received]
    return AuditTotals(
        checked=station.checked,
        tests_checking=sum(1 for t in tests if t.station.checked),
        children=len({(r.path.parent, r.entry.get("pid")) for t in everything for r in t.reports}),
        refused=sum(station_refused(t.station) for t in unmarked),
        marked=sum(1 for t in tests if t.exempt),
        received=sitl.received,
        invalid=sum(t.sitl.invalid for t in unmarked),
        binds=len(audit.binds),
        off_loopback=sum(1 for b in audit.binds if not b.loopback),
        exempt_binds=audit.exempt_binds,
        flying=len(flying),
        flying_example=flying[0] if flying else "",
        failures=failures,
        failed=audit.failed,
    )


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    audit = session.config.stash.get(AUDIT, None)
    if audit is None:
        return
    totals = _session_totals(audit)
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:  # an xdist worker: the controller sums and reports
        workeroutput[WORKER_OUTPUT_KEY] = dataclasses.asdict(totals)
        return
    for worker in audit.workers:
        totals = totals + worker
    failures = [*totals.failures, *audit.worker_failures]
    if totals.flying and totals.checked == 0:
        failures.append(
            f"boundary audit: {totals.flying} test(s) flew the station (e.g. "
            f"{totals.flying_example}) yet it reported no setpoint checked: the audit is vacuous"
        )
    lines = totals.lines()
    lines += [f"FAILED {f}" for f in failures]
    if failures or totals.failed:
        audit.failed = True
        lines.append(f"boundary audit: the dumps are kept in {audit.root}")
    audit.summary = lines
    if failures and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


# -- under pytest-xdist: each worker audits its tests, the controller sums -----------------


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """Give a worker the controller's dump directory to make its own inside, and the
    environment's tally directory from before the controller set its own."""
    audit = node.config.stash[AUDIT]
    node.workerinput[WORKER_ROOT_KEY] = str(audit.root)
    node.workerinput[WORKER_ENV_KEY] = audit.previous_env


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error: object | None) -> None:
    """Keep a finished worker's totals; a worker that sent none fails the session."""
    audit = node.config.stash[AUDIT]
    output = getattr(node, "workeroutput", {}).get(WORKER_OUTPUT_KEY)
    if output is None:
        audit.worker_failures.append(
            f"boundary audit: worker {node.gateway.id} ended without sending its counts "
            f"({error or 'no audit in its output'})"
        )
    else:
        audit.workers.append(AuditTotals(**output))


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    audit = config.stash.get(AUDIT, None)
    if audit is None or not audit.summary:
        return
    for line in audit.summary:
        terminalreporter.write_line(line, red=line.startswith("FAILED"))
