"""What a row-sum solve did (:class:`SolveReport`), and the refusal it gives where it did not converge."""

from __future__ import annotations

from dataclasses import dataclass

from ..base.errors import ConvergenceError


@dataclass
class SolveReport:
    """What a row-sum solve did: iterations, the final residual ``max_i |sum_j w_j A_ij| h_i`` over the solved rows,
    the rows solved for and left free (truncated supports), the seconds it took; with the first-moment correction
    also stage 1's iterations and the first-moment error after both stages, max and RMS over the solved rows of
    ``|sum_j w_j A_ij x_ji^T - I|`` (Frobenius norm; dimensionless). stalled: the residual stopped falling above the
    tolerance (two restart cycles in a row that did not halve the true residual): the attainable accuracy of this
    set in this precision, the round-off of a large correction (``q_max``, the largest ``|q_i|``) — more iterations
    would not help, a looser tolerance would."""

    iterations: int
    residual: float
    solved_rows: int
    free_rows: int
    seconds: float
    converged: bool
    moment_iterations: int = 0
    moment_residual: float = 0.0
    moment_rms: float = 0.0
    stalled: bool = False
    q_max: float = 0.0
    moment_exact: bool = False  # the first moments solved exactly (moment_solve="exact"), not regularised
    moment_inexact: int = 0  # exact solve: solved rows whose moment residual is above the solver's moment_tol
    floor: float = 0.0  # the residual's round-off floor for this correction (1e4 eps (1 + q_max))
    tol: float = 0.0  # the tolerance asked for (a stall counts as usable within 100 tol and under the floor)

    @property
    def usable(self) -> bool:
        """Converged, or stalled at the round-off floor of its correction: the attainable accuracy of this set in
        this precision (a large correction on a set with gaps; float32), reported as reached (``residual``,
        ``stalled``), not refused, within 100 times the tolerance. A solve that ran out of iterations above the
        floor, or stalled far above the tolerance, is not usable."""
        return self.converged or (self.stalled and self.residual <= min(self.floor, 100.0 * self.tol))

    def refusal(self, operator: str, tol: float, knob, advice: str) -> ConvergenceError:
        """The ConvergenceError of this solve where it did not converge: where it stalled, the residual reached,
        why, and (knob: the caller's tolerance parameter, where the user sets it) the tolerance that works; else
        the caller's advice."""
        if self.stalled:
            fix = (f"pass a {knob} above {self.residual:.2g}, or fill the gaps in the set" if knob else
                   "fill the gaps in the set or choose another operator")
            return ConvergenceError(
                f"{operator}: the row-sum correction stalled at residual {self.residual:.3g} after "
                f"{self.iterations} CG iterations, above {knob or 'the tolerance'} = {tol:g}: the round-off floor "
                f"of this set's correction (|q| up to {self.q_max:.3g}: nearly disconnected clusters of particles "
                f"need a large one); {fix}")
        return ConvergenceError(
            f"{operator}: the row-sum correction did not converge: residual {self.residual:.3g} after "
            f"{self.iterations} CG iterations (tolerance {tol:g}); {advice}")
