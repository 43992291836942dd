"""The operator's terminal UI (``gs tui``): a client of the runtime's control socket.

A process of its own (docs/architecture.md, Processes): closing or crashing it never
touches the flight. :mod:`groundstation.tui.app` is the app; each panel is a module of
its own.
Nothing here is imported by the runtime.
"""
