"""The operator protocol: typed messages, the runtime's control socket and its client."""
