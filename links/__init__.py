"""Everything that talks to something outside the process: vehicle link, mocap adapters."""
