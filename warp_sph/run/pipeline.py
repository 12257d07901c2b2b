"""A solver's declared pass pipeline: the ordered steps of one right-hand side (or one end of step), written once.

A scheme declares its passes in launch order when it builds its solver, each with a name, the kernel it launches
and its arguments; a pass the case or the operators do not need is declared with ``when=False`` (or a ``None``
kernel) and is then neither compiled nor launched. Everything else reads the one list: ``run()`` launches it (what
``Solver.rates()`` does), ``kernels()`` is what the solver compiles before the run, ``names()`` what its summary
reports, ``steps()`` what a profile times item by item. Steps that are bookkeeping rather than passes (copies,
volumes, the health check) are declared with ``listed=False``: launched and compiled, not named in the summary.

    p = Pipeline(grid, x, h, device)
    p.build_grid()
    p.gather("summation density", summation_kernel(...), sum_args, (0, nf), when=density == "summation")
    p.launch("eos", eos_kernel, nf, [phys, rho, pressure])
    p.gather("walls", wall_kernel(...), wall_args, (nf, n), when=nw > 0)
    p.gather("interaction", interaction_kernel(...), inter_args, (0, nf))
    p.run()
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import warp as wp


@dataclass(frozen=True)
class Step:
    """One declared step: its name, what runs it, the kernels it launches, whether the summary names it."""

    name: str
    run: Callable[[], None]
    kernels: tuple
    listed: bool = True


class Pipeline:
    """The ordered steps of one evaluation over one particle set (positions x, smoothing lengths h, neighbour
    search grid). Arguments are bound when a step is declared: the arrays of a solver never move (a cell sort
    permutes them in place), and a struct argument is read at each launch (a field set on it later counts)."""

    def __init__(self, grid, x, h, device: str):
        self.grid, self.x, self.h, self.device = grid, x, h, device
        self._steps: list[Step] = []

    # ------------------------------------------------------------------------------------- declaring

    def _add(self, name: str, run: Callable[[], None], kernels: tuple, listed: bool) -> None:
        self._steps.append(Step(name, run, tuple(k for k in kernels if k is not None), listed))

    def build_grid(self, listed: bool = False) -> None:
        """The neighbour search of the current positions (a list refilled only where particles moved enough)."""
        grid, x = self.grid, self.x
        self._add("neighbours", lambda: grid.build(x), (), listed)

    def gather(self, name: str, kernel, args, rows: tuple, when: bool = True, listed: bool = True) -> None:
        """A neighbour pass (a :class:`~warp_sph.neighbours.gather.GatherKernel`) over the particles rows =
        (first, last)."""
        if kernel is None or not when:
            return
        grid, x, h = self.grid, self.x, self.h
        self._add(name, lambda: kernel.launch(grid, x, h, args, rows), (kernel,), listed)

    def launch(self, name: str, kernel, dim: int, inputs: list, when: bool = True, listed: bool = True) -> None:
        """An element-wise kernel over `dim` threads."""
        if kernel is None or not when:
            return
        device, inputs = self.device, list(inputs)
        self._add(name, lambda: wp.launch(kernel, dim=dim, inputs=inputs, device=device), (kernel,), listed)

    def call(self, name: str, fn: Callable[[], None], kernels=(), when: bool = True, listed: bool = True) -> None:
        """Any device work given as a function (an iterative solve, a nested pipeline), with the kernels it
        launches (to compile before the run)."""
        if not when:
            return
        self._add(name, fn, tuple(kernels), listed)

    # --------------------------------------------------------------------------------------- reading

    def run(self) -> None:
        """Launch every step in declaration order (what a solver's ``rates()`` calls)."""
        for s in self._steps:
            s.run()

    def steps(self) -> list[Step]:
        """The declared steps in launch order (a copy: the summary and the profiler read it)."""
        return list(self._steps)

    def kernels(self) -> list:
        """Every kernel the steps launch, once each, in order."""
        out, seen = [], set()
        for s in self._steps:
            for k in s.kernels:
                if id(k) not in seen:
                    seen.add(id(k))
                    out.append(k)
        return out

    def names(self) -> list[str]:
        """The listed steps' names in launch order (a name declared by consecutive steps counts once)."""
        out = []
        for s in self._steps:
            if s.listed and (not out or out[-1] != s.name):
                out.append(s.name)
        return out

    def __bool__(self) -> bool:
        return bool(self._steps)
