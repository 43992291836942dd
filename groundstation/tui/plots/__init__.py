"""The plots of the operator's screen: position, tracking error, inputs against limits."""
