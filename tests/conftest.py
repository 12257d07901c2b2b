"""One pytest process, CPU device, kernels compiled once per session (the kernel cache stays on).

``WARP_SPH_DEVICE=cuda`` runs the suite on a GPU: tests ask :data:`DEVICE` for the device they run on, and the few
that need Warp's CPU compiler (a CPU kernel named explicitly, the generated C++ source) ask :data:`CPU_COMPILER`
and skip, with the reason, where the Warp build has none (the packed CUDA-only Warp of the device machines)."""

import glob
import os
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import warp_sph  # noqa: E402
from warp_sph.ops.passes import gradient_kernel  # noqa: E402

DEVICE = warp_sph.base.config.resolve_device(None)  # cpu, or $WARP_SPH_DEVICE (e.g. cuda on a GPU machine)


def _cpu_compiler() -> bool:
    import warp as wp

    return bool(wp.is_cpu_available())  # False where Warp's LLVM back end (warp-clang) is not there


#: Warp can compile and run CPU kernels in this process
CPU_COMPILER = _cpu_compiler()
NO_CPU_COMPILER = "this Warp build has no CPU compiler (warp-clang absent): CPU kernels cannot be compiled here"


def kernel_source(kernel) -> str:
    """The source Warp generated for a kernel: the C++ of the CPU module where the CPU compiler is there, else the
    CUDA source of the module built for DEVICE (the function bodies are generated alike for both)."""
    import warp as wp

    from warp_sph.base.launch import generated_source

    if CPU_COMPILER:
        return generated_source(kernel)
    module = kernel.module
    wp.load_module(module, device=DEVICE)
    found = sorted(glob.glob(os.path.join(wp.config.kernel_cache_dir, f"wp_{module.name}_*", "*.cu")),
                   key=os.path.getmtime)
    if not found:
        pytest.skip(f"{NO_CPU_COMPILER}, and no CUDA source of module {module.name} in the kernel cache")
    with open(found[-1], encoding="utf-8") as fh:
        return fh.read()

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
                wp.load_module(gradient_kernel(op, "wendland_c2", dim, per, "float64", ordered=True).module,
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
def cpu_compiler():
    if not CPU_COMPILER:
        pytest.skip(NO_CPU_COMPILER)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def dam_break_without_normals():
    """The name of a registered copy of the dam break whose set-up gives no wall normals (unregistered after)."""
    import dataclasses

    base = warp_sph.get_case("dam_break")

    def setup(p):
        out = base.setup(p)
        out.wall_n = None
        return out

    name = "test_dam_break_without_normals"
    warp_sph.register_case(dataclasses.replace(base, name=name, setup=setup))
    yield name
    warp_sph.unregister_case(name)
