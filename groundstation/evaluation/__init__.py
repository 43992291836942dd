"""In-process closed-loop evaluation (``gs eval``): a reference, a controller, the plant."""
