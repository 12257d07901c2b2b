"""One pytest process, CPU device, kernels compiled once per session (the kernel cache stays on)."""

import os
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import warp_sph  # noqa: E402
from warp_sph import factory  # noqa: E402

DEVICE = warp_sph.config.resolve_device(None)  # cpu, or $WARP_SPH_DEVICE (e.g. cuda on a GPU machine)

PERIODIC_PATTERNS = {1: [(False,), (True,)], 2: [(False, False), (True, True)], 3: [(False,) * 3, (True,) * 3]}


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Build and load the operator variants the suite uses, and report the compile time apart."""
    import warp as wp

    t0 = time.perf_counter()
    count = 0
    if DEVICE != "cpu":  # on a GPU each test compiles what it uses: a short run tests what it reaches
        return 0.0
    for op in warp_sph.operator_names():
        for dim, pats in PERIODIC_PATTERNS.items():
            for per in pats:
                wp.load_module(factory.gradient_kernel(op, "wendland_c2", dim, per, "float64", ordered=True).module,
                               device=DEVICE)
                count += 1
    dt = time.perf_counter() - t0
    sys.stderr.write(f"\n[warp-sph] {count} operator kernels loaded on {DEVICE} in {dt:.1f} s (compile or cache)\n")
    return dt


@pytest.fixture
def cpu_only():
    if DEVICE != "cpu":
        pytest.skip("reads the generated CPU source")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
