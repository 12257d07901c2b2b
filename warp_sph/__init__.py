"""warp-sph: SPH gradient operators, schemes and operator-comparison studies on NVIDIA Warp.

This module is the user's face: particle sets, operators and their evaluation, Laplacians, smoothing kernels,
schemes and cases, :func:`simulate`, studies, stability maps, verification, run files and differentiable runs.
Plugin authors (operators, Laplacians, schemes, cases) import from :mod:`warp_sph.plugin`.
"""

from . import _legacy
from ._version import __version__
from .base.errors import ConvergenceError, InputError, RestartWarning, RunInterrupted
from .io import RunResult, read_checkpoint, read_h5md, read_result, write_h5md
from .kernels import SmoothingKernel, evaluate_kernel, get_kernel, kernel_names, register_kernel
from .ops.evaluate import Evaluator, GradientInfo, gradient
from .ops.laplacian import laplacian
from .ops.spec import (LaplacianSpec, OperatorSpec, laplacian_info, laplacian_names, operator_info, operator_names,
                       register_laplacian, register_operator, unregister_operator)
from .particles import Particles, graded_lattice, jittered_lattice, lattice, truncated_block
from .run.adjoint_run import RunGradient, gradient_of_run
from .run.ensemble import simulate_together
from .run.params import Param
from .run.simulate import build_solver, check_run, simulate
from .run.solver import Solver
from .run.specs import (CaseSpec, SchemeSpec, case_names, get_case, get_scheme, register_case, register_scheme,
                        scheme_names, unregister_case, unregister_scheme)
from .tools.runplot import plot_run
from .tools.stability import read_stability_map, stability
from .tools.study import StudyResult, study
from .tools.verify import verify

_legacy.install()

__all__ = [
    "__version__",
    # particle sets
    "Particles", "lattice", "jittered_lattice", "graded_lattice", "truncated_block",
    # operators, Laplacians, kernels
    "OperatorSpec", "operator_names", "operator_info", "register_operator", "unregister_operator",
    "Evaluator", "GradientInfo", "gradient",
    "LaplacianSpec", "laplacian_names", "laplacian_info", "register_laplacian", "laplacian",
    "SmoothingKernel", "kernel_names", "get_kernel", "register_kernel", "evaluate_kernel",
    # schemes, cases and runs
    "SchemeSpec", "CaseSpec", "Param", "Solver", "scheme_names", "case_names", "get_scheme", "get_case",
    "register_scheme", "register_case", "unregister_scheme", "unregister_case",
    "simulate", "simulate_together", "build_solver", "check_run", "RunResult", "read_result", "read_checkpoint",
    "write_h5md", "read_h5md",
    "gradient_of_run", "RunGradient",
    # studies, stability maps, verification
    "study", "StudyResult", "stability", "read_stability_map", "verify",
    # pictures of runs
    "plot_run",
    # errors
    "InputError", "RestartWarning", "RunInterrupted", "ConvergenceError",
]
