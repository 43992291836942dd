"""The application: configuration, estimator, control loop, supervisor, recorder, the ``gs`` CLI."""
