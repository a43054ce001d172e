"""Shared fixtures: robots and retargeters are slow to build, so build them once."""
from __future__ import annotations

import pytest
from hypothesis import settings

# The same examples on every run (CI must not depend on luck); each test's own
# @settings still sets how many.
settings.register_profile("wavesync", derandomize=True, deadline=None)
settings.load_profile("wavesync")


def pytest_report_header(config):
    """Which BLAS kernel numpy runs (OPENBLAS_CORETYPE selects it; docs/determinism.md)."""
    import numpy  # noqa: F401 - loads the BLAS that threadpoolctl inspects
    from threadpoolctl import threadpool_info

    kernels = ", ".join(f"{i['internal_api']} {i.get('architecture', '?')}" for i in threadpool_info()
                        if i.get("user_api") == "blas")
    return f"BLAS kernel: {kernels or 'unknown'}"


@pytest.fixture(scope="session")
def g1():
    from wavesync_motion.robot_model.model import Robot

    return Robot.load("g1")


@pytest.fixture(scope="session")
def talos():
    from wavesync_motion.robot_model.model import Robot

    return Robot.load("talos")


@pytest.fixture(scope="session")
def g1_retargeter(g1):
    from wavesync_motion.mocap.retargeting import Retargeter, RetargetOptions

    return Retargeter(g1, RetargetOptions(self_collision=True))
