"""Settings for the whole suite."""

from __future__ import annotations

import os

import pytest
from xdist.plugin import pytest_xdist_auto_num_workers as xdist_auto_workers


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto`` runs half again as many workers as xdist would (3 on 2 cores).

    Why: a quarter of the suite's time is spent waiting, on subprocesses starting up (each imports the
    stack, about 2 s) and on tests that run in real time (e-stop waits, a watchdog, real-time dry runs).
    Measured on the 2-core development machine: with 2 workers the suite kept 1.51 cores busy and took
    504 s, with 3 it kept 1.64 busy and took 339 s (an hour apart on a noisy machine, so the gain is
    smaller than that ratio; both runs passed whole). ``PYTEST_XDIST_AUTO_NUM_WORKERS`` still rules.
    """
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return xdist_auto_workers(config)
    cores = xdist_auto_workers(config)
    return max(1, cores + cores // 2)
