"""The operator's app: one screen of panels, plots and events; commands on keys.

:class:`GroundStationApp` is a client of the runtime's control socket
(:class:`~groundstation.operator.client.ControlClient`, its reader in a thread of its
own): it polls the snapshots received at :data:`POLL_HZ` and the plot samples at
:data:`PLOT_HZ`, and sends each command from a worker, so the screen never waits on
the runtime and the runtime never waits on the screen. With ``sitl=True`` it starts
the runtime (``gs run --sitl --manual``) as a child process first.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path

from textual import work
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Container, Horizontal
from textual.reactive import reactive
from textual.widgets import Footer, Static

from groundstation.flight.supervisor import AIRBORNE, Command, Phase
from groundstation.operator.client import ControlClient, ControlClientError
from groundstation.operator.protocol import EventRecord, Hello, StateSnapshot
from groundstation.tui.choice import ChoiceScreen
from groundstation.tui.panels.base import Panel
from groundstation.tui.panels.controller import ControllerPanel
from groundstation.tui.panels.events import EventLog
from groundstation.tui.panels.link import LinkPanel
from groundstation.tui.panels.mocap import MocapPanel
from groundstation.tui.panels.phase import FlightPanel
from groundstation.tui.plots.error import ErrorPlot
from groundstation.tui.plots.inputs import InputsPlot
from groundstation.tui.plots.position import PositionPlot
from groundstation.tui.runtime_process import RuntimeProcess

POLL_HZ = 5.0
"""How often the panels take the snapshots received."""
PLOT_HZ = 2.0
"""How often the plots are redrawn."""
CONNECT_TIMEOUT_S = 30.0
"""How long a connect waits for the socket (the runtime child needs a moment)."""
COMMAND_TIMEOUT_S = 5.0
ON_THE_FLOOR = frozenset({Phase.LANDED, Phase.KILLED})
"""Phases that, disarmed, end a flight (quitting in an airborne one asks first)."""


class GroundStationApp(App[None]):
    """``gs tui``: watch and command one flight.

    Parameters
    ----------
    attach
        The control socket of a running ``gs run`` (``None`` with ``sitl``).
    sitl
        Start ``gs run --sitl --manual`` as a child and attach to it.
    runtime_options
        Extra ``gs run`` options for that child (``--lockstep``, ``--ref``, ...).
    """

    CSS_PATH = "app.tcss"
    TITLE = "gs tui"
    ENABLE_COMMAND_PALETTE = False
    HORIZONTAL_BREAKPOINTS = [(0, "-narrow"), (100, "-wide")]
    BINDINGS = [
        Binding("c", "connect", "Connect"),
        Binding("a", "arm", "Arm"),
        Binding("t", "takeoff", "Take off"),
        Binding("r", "track", "Track"),
        Binding("s", "stop", "Stop"),
        Binding("l", "land", "Land"),
        Binding("k", "kill", "KILL", priority=True),
        Binding("q", "quit_station", "Quit"),
    ]

    connected = reactive(False)
    """Whether the control socket is connected."""
    phase = reactive(Phase.DISCONNECTED)
    """The supervisor's phase in the latest snapshot."""
    armed = reactive(False)
    """Whether the vehicle reports armed."""
    message = reactive("")
    """The status line: the last command's answer, or what went wrong."""

    def __init__(
        self,
        attach: str | Path | None = None,
        sitl: bool = False,
        runtime_options: list[str] | None = None,
    ) -> None:
        super().__init__()
        self.attach_path = None if attach is None else Path(attach)
        self.sitl = sitl
        self.runtime_options = list(runtime_options or [])
        self.runtime: RuntimeProcess | None = None
        """The runtime child (``sitl`` only)."""
        self.client: ControlClient | None = None
        self.hello: Hello | None = None
        self.latest: StateSnapshot | None = None
        self.replies: list[tuple[Command, bool, str]] = []
        """Every command's ``(command, accepted, reason)``, in order."""
        self.flight_over: str | None = None
        """The server's goodbye (or why the connection ended)."""
        self.leave_flying = False
        """Set when the operator quit without landing: the runtime is left running."""
        self.quit_cleanly = False
        """Set when the operator quit (not on a crash): only then is the runtime stopped."""
        self._quit_when_landed = False

    # --- layout -----------------------------------------------------------------------

    def compose(self) -> ComposeResult:
        """Status line, the four panels, the plots, the event log, the footer."""
        yield Static(id="status")
        with Container(id="panels"):
            yield LinkPanel(id="link")
            yield MocapPanel(id="mocap")
            yield ControllerPanel(id="controller")
            yield FlightPanel(id="flight")
        with Horizontal(id="plots"):
            yield PositionPlot(id="position")
            yield ErrorPlot(id="error")
            yield InputsPlot(id="inputs")
        yield EventLog(id="events")
        yield Footer()

    def on_mount(self) -> None:
        """Start polling, and connect (starting the runtime first with ``sitl``)."""
        self.set_interval(1.0 / POLL_HZ, self.poll)
        self.set_interval(1.0 / PLOT_HZ, self.redraw_plots)
        self.show_status()
        if self.sitl or self.attach_path is not None:
            self.action_connect()

    # --- reactive watchers ------------------------------------------------------------

    def watch_connected(self, connected: bool) -> None:
        """Redraw the status line."""
        self.show_status()

    def watch_phase(self, phase: Phase) -> None:
        """Mark the screen by phase (the CSS colours a kill)."""
        self.screen.set_class(phase is Phase.KILLED, "killed")
        self.screen.set_class(phase in AIRBORNE, "flying")

    def watch_armed(self, armed: bool) -> None:
        """Mark the screen armed (the CSS colours the status line)."""
        self.screen.set_class(armed, "armed")

    def watch_message(self, message: str) -> None:
        """Redraw the status line."""
        self.show_status()

    def show_status(self) -> None:
        """The status line: where attached, and the last message."""
        if not self.is_mounted:
            return
        if self.connected and self.hello is not None:
            where = f"runtime pid {self.hello.pid} at {self.attach_path}"
        elif self.flight_over:
            where = f"flight over: {self.flight_over}"
        else:
            where = "not connected (c: connect)"
        text = where if not self.message else f"{self.message} | {where}"
        self.query_one("#status", Static).update(text)

    # --- the socket -------------------------------------------------------------------

    def action_connect(self) -> None:
        """Connect (with --sitl: start the runtime first if none runs)."""
        if self.connected:
            self.message = "already connected"
            return
        if self.sitl and (self.runtime is None or not self.runtime.alive()):
            self.runtime = RuntimeProcess(self.runtime_options)
            self.attach_path = self.runtime.socket_path
            self.flight_over = None
            self.message = f"runtime started (pid {self.runtime.process.pid})"
        if self.attach_path is None:
            self.message = "nothing to attach to: start with --sitl or --attach PATH"
            return
        self.connect_worker(self.attach_path)

    @work(thread=True, exclusive=True, group="connect")
    def connect_worker(self, path: Path) -> None:
        """Connect in a thread (the connect retries until the socket exists)."""
        client = ControlClient(path)
        try:
            hello = client.connect(CONNECT_TIMEOUT_S)
        except ControlClientError as exc:
            client.close()
            self.call_from_thread(setattr, self, "message", f"connect failed: {exc}")
            return
        self.call_from_thread(self.attached, client, hello)

    def attached(self, client: ControlClient, hello: Hello) -> None:
        """Take a connected client."""
        if self.client is not None:
            self.client.close()
        self.client, self.hello, self.flight_over = client, hello, None
        self.connected = True
        self.message = "connected"
        self.poll()

    def poll(self) -> None:
        """Take the snapshots received since the last poll and redraw the panels."""
        client = self.client
        if client is None or not self.is_running:
            return
        events: list[EventRecord] = []
        for snapshot in client.snapshots(timeout_s=0):
            events += snapshot.events
            self.latest = snapshot
        if self.latest is not None:
            self.phase = self.latest.phase
            self.armed = self.latest.link.armed
            for panel in self.query(Panel).results(Panel):
                panel.show(self.latest, self.hello)
        self.query_one(EventLog).add(events)
        errors = client.take_errors()
        if errors:  # the server sent what this client cannot read: say so, carry on
            self.message = f"protocol error: {errors[-1]}"
            self.notify(self.message, severity="error")
        if client.closed and self.connected:
            self.flight_over = client.bye or "connection closed"
            self.connected = False
        if self._quit_when_landed and (not self.connected or self.on_the_floor()):
            self.quit_cleanly = True
            self.exit()

    def on_the_floor(self) -> bool:
        """Whether the flight is over: landed or killed, and disarmed."""
        return self.phase in ON_THE_FLOOR and not self.armed

    def redraw_plots(self) -> None:
        """Redraw the plots from the samples received (when they are shown)."""
        if self.client is None or not self.is_running:
            return
        samples = self.client.samples()
        for plot in (self.query_one(PositionPlot), self.query_one(ErrorPlot)):
            if plot.display:
                plot.show(samples)
        inputs = self.query_one(InputsPlot)
        if inputs.display:
            inputs.show(samples, None if self.hello is None else self.hello.limits)

    # --- commands ---------------------------------------------------------------------

    def send(self, command: Command) -> None:
        """Send ``command`` from a worker; its answer lands in :attr:`message`."""
        self.run_worker(self._send(command), group="commands")

    async def _send(self, command: Command) -> None:
        name = command.value
        client = self.client
        if client is None or client.closed:
            self.message = f"{name}: not connected"
            self.notify(f"{name}: not connected", severity="error")
            return
        try:
            reply = await asyncio.to_thread(client.command, command, COMMAND_TIMEOUT_S)
            accepted, reason = reply.accepted, reply.reason
        except ControlClientError as exc:
            accepted, reason = False, str(exc)
        self.replies.append((command, accepted, reason))
        self.message = f"{name}: {reason}" if accepted else f"{name} REFUSED: {reason}"
        if not accepted:
            self.notify(f"{name} refused: {reason}", severity="error")

    def ask(self, question: str, yes: str, then: Callable[[], None]) -> None:
        """Ask ``question``; ``then()`` on ``y`` (or Enter)."""

        def answered(value: str | None) -> None:
            if value == "yes":
                then()
            else:
                self.message = "cancelled"

        self.push_screen(
            ChoiceScreen(question, [("y", yes, "yes"), ("n", "no", "no")], "no"), answered
        )

    def action_arm(self) -> None:
        """Arm the vehicle (asks first)."""
        self.ask("Arm the vehicle?", "arm", lambda: self.send(Command.ARM))

    def action_takeoff(self) -> None:
        """Take off and hover (asks first)."""
        self.ask("Take off and hover?", "take off", lambda: self.send(Command.TAKEOFF))

    def action_track(self) -> None:
        """Start tracking the reference (from hover)."""
        self.send(Command.TRACK)

    def action_stop(self) -> None:
        """Stop tracking: back to hover."""
        self.send(Command.STOP)

    def action_land(self) -> None:
        """Land."""
        self.send(Command.LAND)

    def action_kill(self) -> None:
        """Kill: forced disarm, now, no question."""
        if isinstance(self.screen, ChoiceScreen):
            self.pop_screen()
        self.send(Command.KILL)

    def action_quit_station(self) -> None:
        """Quit (while flying: asks, and lands first by default)."""
        if not (self.connected and self.phase in AIRBORNE):
            self.quit_cleanly = True
            self.exit()
            return

        def answered(value: str | None) -> None:
            if value == "land":
                self._quit_when_landed = True
                if self.phase is not Phase.LANDING:
                    self.send(Command.LAND)
                self.message = "landing, then quitting"
            elif value == "quit":
                self.leave_flying = True
                self.exit()

        answers = [("l", "land, then quit", "land"), ("y", "quit now, leave it flying", "quit")]
        self.push_screen(ChoiceScreen("The vehicle is flying.", answers, "cancel"), answered)

    # --- the end ----------------------------------------------------------------------

    def shutdown(self) -> str:
        """After the app: close the client; stop the runtime child if the operator quit.

        A runtime left flying (quit without landing) or behind a crashed UI runs on.

        Returns
        -------
        str
            What became of the runtime (for the terminal).
        """
        if self.client is not None:
            self.client.close()
        if self.runtime is None:
            return ""
        if (self.leave_flying or not self.quit_cleanly) and self.runtime.alive():
            return (
                f"gs tui: the runtime flies on (pid {self.runtime.process.pid}); "
                f"attach with gs tui --attach {self.runtime.socket_path}"
            )
        code = self.runtime.stop(grace_s=5.0 if self.on_the_floor() else 0.0)
        return f"gs tui: runtime exited ({code}); its log: {self.runtime.log_path}"
