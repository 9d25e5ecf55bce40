"""Settings for every test directory."""

from __future__ import annotations

import signal


def pytest_configure(config):
    # pytest-xdist workers ignore SIGINT (the controller process handles Ctrl-C), and an ignored
    # signal stays ignored in every child process they start: the Ctrl-C tests (SIGINT to a real
    # `gpsafe reproduce`, to a native episode) would then test nothing or fail. A worker gets
    # Python's own handler back, which its children reset to the default on exec.
    if hasattr(config, "workerinput"):
        signal.signal(signal.SIGINT, signal.default_int_handler)
