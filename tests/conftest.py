import os

os.environ.setdefault("MUJOCO_GL", "egl")
# Small matrices: threaded BLAS/OpenMP only adds latency spikes on a 2-core machine.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from robots import load_robot


@pytest.fixture(scope="session")
def go2():
    return load_robot("go2")


@pytest.fixture(scope="session")
def g1():
    return load_robot("g1")


@pytest.fixture(params=["go2", "g1"], scope="session")
def robot(request):
    return load_robot(request.param)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
