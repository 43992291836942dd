"""The suite's plugins, for every test: the boundary and bind audits
(:mod:`tests.support.audit`) and the shared fixtures (:mod:`tests.support.fixtures`)."""

pytest_plugins = ["tests.support.audit", "tests.support.fixtures"]
