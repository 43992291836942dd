"""Flight logs: the recorder that writes them, the reader, the report, the tracking metrics."""
