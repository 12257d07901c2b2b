"""The weakly-compressible solver: the device state of one run and its right-hand side (docs/theory.md §3).

``rates()`` is one evaluation: neighbours, summation density or h from the volume where the case asks, the EOS,
the wall state, the correction matrix and density gradient where a term or an operator reads them, then the fused
interaction loop. The integrator (position Verlet, predictor-corrector or RK4) advances x, u and rho' through the
state vector; shifting and the health check end each step.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sph.config import init, numpy_dtype, resolve_device, resolve_dtype
from warp_sph.errors import InputError, check_choice
from warp_sph.factory import correction_args, correction_kernel, gradient_args, gradient_kernel
from warp_sph.laplacian import laplacian_info, moment_args, moment_array, moment_kernel
from warp_sph.gather import pair_counts
from warp_sph.integrators import StateVar, StateVector
from warp_sph.kernels import get_kernel
from warp_sph.neighbours import CellOrder, NeighbourGrid
from warp_sph.registry import operator_info
from warp_sph.rowsum import RowSumSolver
from warp_sph.solver import Solver
from warp_sph.timestep import DeviceClock, FailureRecord, blocks
from warp_sph.types import warp_types

from . import elementwise, passes
from .physics import TERMS, physics_struct

#: the gradient that supplies grad rho (Antuono diffusion) and grad h (operators on variable h)
AUX_GRADIENT = "renormalised"
#: what shifting_correction accepts: none (a shifted particle keeps the fields of its old position) or taylor (the
#: ALE correction f_i <- f_i + grad f_i . d_i of u and rho' with the AUX_GRADIENT of the unshifted set, where the
#: correction matrix did not fall back; docs/theory.md §3.8)
SHIFTING_CORRECTIONS = ("none", "taylor")
#: the row-sum correction of operators that read it (lacome_consistent) is solved to ROW_SUM_START_TOL at set-up;
#: then every right-hand side runs `row_sum_iterations` CG iterations warm-started from the last q, and a row
#: residual max |rho_i| h_i above `row_sum_tol` fails the run. Rows whose Shepard sum is below `row_sum_surface`
#: (a free surface) are left free, walls keep q = 0
ROW_SUM_START_TOL = 1e-10
#: wall pairs summed without the operators' correction matrices: none, the continuity sum's, or both sums'
WALL_PAIRS = ("none", "divergence", "both")
#: the artificial viscosity in the fluid-wall pairs (`wall_artificial_viscosity`), and the term each option adds
WALL_ARTIFICIAL_VISCOSITY = ("full", "normal", "none")
WALL_AV_TERMS = {"normal": "wall_pairs_av_normal", "none": "wall_pairs_inviscid"}
#: the wall strip of the dam break's water depth at the left wall, as a fraction of the initial fluid's width: at a
#: free-slip wall the surface leaves the wall level (dh/dx = 0 there by symmetry), so the strip's mean depth is
#: the depth at the wall to O(strip^2), and it sees several columns of particles, not the one that touches the wall
WALL_STRIP = 0.1


def check_operators(ops: dict, params: dict) -> None:
    """The pairing rules: continuity needs a divergence exact for constants, momentum a conservative pressure
    gradient (their duality makes the semi-discrete energy exchange exact, docs/theory.md §2.2 item 2)."""
    from warp_sph.errors import check_support

    check_support(float(params["h_factor"]), 1.0, get_kernel(params["kernel"]).support, "every particle")
    div, grad = operator_info(ops["divergence"]), operator_info(ops["pressure_gradient"])
    forms = {s.pair_gradient for s in (div, grad) if s.needs_correction}
    if len(forms) > 1:
        raise InputError(f"the divergence {div.name!r} and the pressure gradient {grad.name!r} read correction matrices "
                         f"of different pair gradients ({', '.join(sorted(forms))}); pair operators of one family, "
                         f"e.g. renormalised / renormalised_conservative or lacome_consistent_strong / "
                         f"lacome_consistent")
    if div.needs_row_sum and grad.needs_row_sum and div.flux_pair is not grad.flux_pair:
        raise InputError(f"{div.name!r} and {grad.name!r} correct different pair gradients by row sums; use one "
                         f"family for both slots")
    if not div.exact_constant and not params["allow_pairing"]:
        raise InputError(
            f"divergence operator {div.name!r} is not exact for constants: a uniform velocity would change the "
            f"density (continuity needs the difference form); use 'classic', 'renormalised' or 'lacome_strong', "
            f"or pass allow_pairing=True to run it anyway (recorded in the result)")
    visc = laplacian_info(ops.get("viscosity", "morris_normalised"))
    if not visc.symmetric and not params["allow_pairing"]:
        raise InputError(
            f"viscosity Laplacian {visc.name!r} is not symmetric: the viscous forces would not conserve momentum; "
            f"use 'morris', 'morris_normalised' or 'morris_tensor', or pass allow_pairing=True to run it anyway "
            f"(recorded in the result)")
    if not grad.conservative and not params["allow_pairing"]:
        raise InputError(
            f"pressure-gradient operator {grad.name!r} is not conservative: momentum would not be conserved; use "
            f"'conservative' (the adjoint of 'classic'), 'renormalised_conservative' or 'lacome', or pass "
            f"allow_pairing=True to run it anyway (recorded in the result)")
    check_choice("integrator", params["integrator"], WCSPHSolver.integrators)
    check_choice("shifting_correction", params.get("shifting_correction", "none"), SHIFTING_CORRECTIONS)
    wall = params.get("wall_pairs_uncorrected", "none")
    check_choice("wall_pairs_uncorrected", wall, WALL_PAIRS)
    if wall != "none" and not (div.needs_correction or (wall == "both" and grad.needs_correction)):
        raise InputError(f"wall_pairs_uncorrected={wall} leaves out correction matrices at the walls, but "
                         f"{div.name!r}" + (f" and {grad.name!r} read none" if wall == "both" else " reads none")
                         + "; use it with 'renormalised' / 'renormalised_conservative' (or another corrected pair), "
                         "or keep wall_pairs_uncorrected=none")


class TankSolver(Solver):
    """What the particle schemes of a tank with Adami walls share (wcsph, and sph_ale, which runs its cases): the
    gravity ramp, the cell-order sorting on absolute chunk numbers, the failing particle's set-up number and the
    diagnostics row. A subclass names the argument structs that carry the constants (``phys_holders``) and may add
    to the row (``extra_record``)."""

    #: attribute names of the argument structs holding ``phys`` (updated when gravity ramps)
    phys_holders = ("wall_args",)

    # ------------------------------------------------------------------------------------------- set-up

    def _layout(self):
        """Counts, spacing and smoothing length of the fluid-then-walls set; returns (kernel, positions, velocities,
        pad) with positions and velocities as (n, dim) numpy arrays and pad(a) widening them to 3 components."""
        setup, params = self.setup, self.params
        self.kname = params["kernel"]
        self.dim = setup.dim
        self.nf, self.nw = nf, nw = len(setup.fluid_x), len(setup.wall_x)
        self.n = nf + nw
        self.particles = nf
        self.dx = setup.dx
        self.hf = float(params["h_factor"])
        self.hval = self.hf * self.dx
        xs = np.concatenate([setup.fluid_x, setup.wall_x]) if nw else setup.fluid_x
        vs = np.concatenate([setup.fluid_v, setup.wall_v]) if nw else setup.fluid_v
        return get_kernel(self.kname), xs, vs, lambda a: np.pad(a, ((0, 0), (0, 3 - a.shape[1])))

    def _domain(self, xs, K, h_max: float) -> None:
        """Periodic box, the bounds a particle must stay inside (a particle beyond the walls' extent, or without
        walls half the set's size away, has left the domain) and the neighbour grid for smoothing lengths up to
        h_max."""
        setup, dim, nw, hval, vec = self.setup, self.dim, self.nw, self.hval, self.vec
        self.periodic = periodic = tuple(setup.periodic)
        box = setup.box
        self.lo = vec(*(list(box[:, 0]) + [0.0] * (3 - dim))) if box is not None else vec()
        self.L = vec(*(list(box[:, 1] - box[:, 0]) + [1.0] * (3 - dim))) if box is not None else vec(1.0, 1.0, 1.0)
        span = xs.max(axis=0) - xs.min(axis=0)
        big = 1e30
        dlo = [xs[:, a].min() - (0.5 * span[a] if nw == 0 else 4 * hval) if not periodic[a] else -big
               for a in range(dim)]
        dhi = [xs[:, a].max() + (0.5 * span[a] if nw == 0 else 4 * hval) if not periodic[a] else big
               for a in range(dim)]
        self.dom_lo = vec(*(dlo + [-big] * (3 - dim)))
        self.dom_hi = vec(*(dhi + [big] * (3 - dim)))
        extent = np.stack([xs.min(axis=0) - 4 * hval, xs.max(axis=0) + 4 * hval], axis=1)
        self.grid = NeighbourGrid(self.x, dim, K.support * h_max, K.support, box, periodic, self.dtype, self.device,
                                  extent=extent, skin=float(self.params["neighbour_skin"]))

    def _set_physics(self, alpha: float, delta: float) -> None:
        """The constants struct every kernel reads (artificial viscosity alpha and diffusion delta as the scheme
        uses them)."""
        setup, T, vec = self.setup, self.T, self.vec
        phys = self.phys = physics_struct(self.dtype)()
        g = np.zeros(3)
        if setup.gravity is not None:
            g[: self.dim] = setup.gravity
        self.g_full = g.copy()
        phys.g = vec(*g)
        phys.nu, phys.alpha, phys.delta, phys.c0 = T(setup.nu), T(alpha), T(delta), T(setup.c0)
        phys.rho0, phys.gamma, phys.p_bg = T(setup.rho0), T(setup.gamma), T(setup.p_bg)
        self.tait_B = setup.rho0 * setup.c0**2 / setup.gamma  # p = B ((rho/rho0)^gamma - 1) + p_bg
        phys.tait_B = T(self.tait_B)
        phys.wall_clamp = int(setup.wall_clamp)

    def _correction_args(self, w) -> None:
        """The argument structs of the correction-matrix passes (mean-h, and own-h where an operator reads it) and
        of the grad h estimate, with quadrature weights w."""
        T = self.T
        lam = T(float(self.params["surface_lambda"]))
        c = self.corr_args = correction_args(self.dtype)()
        c.w, c.grad_h, c.det_min, c.cond_max, c.lam_min, c.B, c.flag = w, self.no_vec, T(1e-6), T(1e3), lam, \
            self.B, self.flag
        if self.corr_op is not None:
            c = self.corr_op_args = correction_args(self.dtype)()
            c.w, c.grad_h, c.det_min, c.cond_max, c.lam_min, c.B, c.flag = w, self.grad_h, T(1e-6), T(1e3), lam, \
                self.B_op, self.flag
        if self.ghk is not None:
            g = self.gh_args = gradient_args(self.dtype)()
            g.w, g.grad_h, g.B, g.q, g.f, g.out = w, self.no_vec, self.B, self.no_vec, self.h.reshape((self.n, 1)), \
                self.grad_h2

    # ------------------------------------------------------------------------------------------ hooks

    def set_gravity(self, t: float) -> None:
        ramp = self.setup.gravity_ramp
        if ramp > 0 and "gravity" in self.terms:  # Adami (2012) eq. 13: g ramped over t_damp
            f = 0.5 * (math.sin(math.pi * (min(t / ramp, 1.0) - 0.5)) + 1.0)
            self.phys.g = self.vec(*(self.g_full * f))
            for name in self.phys_holders:
                getattr(self, name).phys = self.phys

    after_chunk = set_gravity

    def after_restore(self, t: float) -> None:
        self.set_gravity(t)
        self.grid.refill_at_reference()  # the neighbour list of the restored state (bit-identical restarts)
        # the wall normals are set-up data, not state: put them in the restored slot order
        self.wall_n.assign(self.normals[self.cells.order.numpy()].astype(numpy_dtype(self.dtype)))

    def _not_free_slip(self, terms, normals: bool) -> str:
        """Why this case's walls are not free-slip walls (with the normals the case gives, where asked): the
        reason, for a refusal, or '' where they are."""
        if "walls" not in terms:
            return "has no walls"
        if "no_slip" in terms:
            return "has no-slip walls (their friction is the viscous term's, and real)"
        if normals and self.setup.wall_n is None:
            return "has walls without normals (it gives no wall normals: WCSPHSetup(wall_n=...))"
        return ""

    def _restrict_wall_rows(self, *passes_over_walls) -> None:
        """The neighbour list's wall rows keep only their fluid neighbours where no pass but the wall pass (which
        reads only those) runs over them: most wall rows are then empty and the wall pass costs little. The walls
        sit behind the fluid in slot order (CellOrder's split); a pass over wall rows that is not declared to read
        only fluid neighbours is refused at its launch (GatherKernel.below_split_only), so a pass left out of
        ``passes_over_walls`` cannot read a truncated row."""
        if self.nw and not any(k is not None for k in passes_over_walls):
            self.grid.restrict_rows(self.nf)

    def _wall_normals(self, pad) -> None:
        """The walls' unit normals the case gives (zero rows for the fluid, and everywhere where it gives none),
        kept in the set-up's order (self.normals) and on the device (self.wall_n, which follows the cell sorts)."""
        setup, nf, dim = self.setup, self.nf, self.dim
        normals = np.zeros((self.n, dim)) if setup.wall_n is None else \
            np.concatenate([np.zeros((nf, dim)), setup.wall_n])
        self.normals = pad(normals)
        self.wall_n = wp.array(self.normals.astype(numpy_dtype(self.dtype)), dtype=self.vec, device=self.device)

    def before_chunk(self, counter: int) -> None:
        # on absolute chunk numbers, so that a restart sorts where the uninterrupted run did
        if self.reorder_chunks and (counter // self.chunk) % self.reorder_chunks == 0:
            self.cells.apply(self.x)

    def _diagnostic_arrays(self) -> None:
        """The per-block partial sums of the diagnostics and the dam break's gauges: the floor rows and the wall
        column of the initial fluid (its front on the floor and residual column height; harmless elsewhere), a
        histogram of the wall column's heights in bins of dx / 2 (the bottom-connected column height), and the
        wall strip: the first WALL_STRIP of the initial fluid's width (x from its left edge), whose fluid volume
        over its area in the other directions (its width times the fluid's extent in z) is the water depth at the
        left wall."""
        self.diag_parts = wp.zeros((blocks(self.nf), 12), dtype=wp.float64, device=self.device)
        x0 = self.setup.fluid_x
        self.diag_floor = float(x0[:, 1].min()) + 2.5 * self.dx if self.dim > 1 else 0.0
        self.diag_col = float(x0[:, 0].min()) + 1.0 * self.dx
        edge = float(x0[:, 0].min()) - 0.5 * self.dx
        width = WALL_STRIP * (float(x0[:, 0].max()) + 0.5 * self.dx - edge)
        self.strip_x = edge + width
        self.strip_area = width * (float(np.ptp(x0[:, 2])) + self.dx if self.dim > 2 else 1.0)
        self.col_bin = 0.5 * self.dx
        top = float(x0[:, 1].max()) if self.dim > 1 else 0.0
        self.col_hist = wp.zeros(int(top / self.col_bin) + 8, dtype=wp.int32, device=self.device)
        self.col_hist_k = elementwise.column_histogram_kernel(self.dtype)

    def _connected_column(self) -> float:
        """The top of the fluid in the wall column that is connected to the floor: the upper edge of the last
        occupied bin (dx / 2) below the first gap of at least two spacings (four empty bins), so that drops and
        particles detached from the column above it do not count (the column's highest centre, column_y, does).
        NaN where the column's lowest particle is not on the floor (within the floor rows)."""
        if self.dim < 2:
            return float("nan")
        self.col_hist.zero_()
        wp.launch(self.col_hist_k, dim=self.nf, inputs=[self.x, self.diag_col, 1.0 / self.col_bin, self.col_hist],
                  device=self.device)
        occupied = np.flatnonzero(self.col_hist.numpy() > 0)
        if occupied.size == 0 or occupied[0] * self.col_bin > self.diag_floor:
            return float("nan")  # no fluid at the wall, or none on the floor there (no column to measure)
        gaps = np.flatnonzero(np.diff(occupied) > 4)  # more than four bins between occupied ones: >= 2 dx empty
        last = occupied[gaps[0]] if gaps.size else occupied[-1]
        return float((last + 1) * self.col_bin)

    def fluid_pairs(self, res) -> int:
        """Interacting pairs of the fluid particles at the final positions (-1 after a failure)."""
        if res.status != "ok":
            return -1
        self.grid.build(self.x)
        return int(pair_counts(self.grid, self.x, self.h, (0, self.nf)).numpy().astype(np.int64).sum())

    def capture_key(self):
        return tuple(self.phys.g)

    def dt_particle(self) -> int:
        return int(np.argmin(self.bound.numpy()[: self.nf]))

    def particle_id(self, slot: int) -> int:
        return int(self.cells.order.numpy()[slot])

    def extra_record(self, row: dict) -> None:
        """Add scheme-specific diagnostics to a row (default: nothing)."""

    def _probes(self) -> list:
        """The pressure gauges the case names (setup.probes): their kernel (to load with the scheme's), or []."""
        names = list(self.setup.probes)
        self.probe_names = names
        self.probe_k = None
        if not names:
            return []
        pts = np.zeros((len(names), 3))
        pts[:, : self.dim] = np.stack([self.setup.probes[k] for k in names])
        self.probe_x = wp.array(pts.astype(numpy_dtype(self.dtype)), dtype=self.vec, device=self.device)
        self.probe_out = wp.zeros(len(names), dtype=wp.float64, device=self.device)
        self.probe_k = elementwise.probe_kernel(self.kname, self.dim, self.dtype)
        return [self.probe_k]

    def _record_probes(self, row: dict) -> None:
        if self.probe_k is None:
            return
        wp.launch(self.probe_k, dim=len(self.probe_names),
                  inputs=[self.grid.context, self.x, self.p, self.m, self.rho, self.h, self.nf,
                          self.T(self.setup.rho0), self.probe_x, self.probe_out], device=self.device)
        for name, v in zip(self.probe_names, self.probe_out.numpy()):
            row[f"pressure_{name}"] = float(v)

    def record(self) -> dict:
        """Reduced on the device in float64 per block of particles; the host reads 12 numbers per block."""
        wp.launch(self.diag_k, dim=self.diag_parts.shape[0], inputs=[self.nf, self.x, self.v, self.rho, self.m,
                                                                     self.diag_floor, self.diag_col,
                                                                     self.setup.rho0, self.strip_x, 1.0 / self.dx,
                                                                     self.diag_parts], device=self.device)
        P = self.diag_parts.numpy()
        c = self.clock.clock.numpy()
        rho0 = self.setup.rho0
        row = {"t": float(c[0]), "dt": float(c[2]), "mass": math.fsum(P[:, 0]),
               "kinetic_energy": 0.5 * math.fsum(P[:, 1]), "max_velocity": float(np.sqrt(P[:, 2].max())),
               "density_min": rho0 + float(P[:, 3].min()), "density_max": rho0 + float(P[:, 4].max())}
        for a, k in enumerate(("momentum_x", "momentum_y", "momentum_z")):
            row[k] = math.fsum(P[:, 5 + a]) if a < self.dim else 0.0
        row["front_x"] = float(P[:, 8].max())
        row["front_floor_x"] = float(P[:, 9].max())
        row["column_y"] = float(P[:, 10].max())
        row["column_connected_y"] = self._connected_column()
        row["wall_depth"] = math.fsum(P[:, 11]) / self.strip_area
        self._record_probes(row)
        self.extra_record(row)
        if self.rowsum is not None:  # the row residual max |rho_i| h_i the last step's iterations left
            row["row_sum_residual"] = self.rowsum.residual()
        return row


class WCSPHSolver(TankSolver):
    integrators = ("verlet", "predictor_corrector", "rk4")
    phys_holders = ("inter_args", "wall_args")

    def __init__(self, case, params: dict, ops: dict):
        init()
        super().__init__(case, params, ops, resolve_device(params["device"]), resolve_dtype(params["dtype"]),
                         params["integrator"])
        self.setup = case.setup(params)
        self.T, self.vec, self.mat = warp_types(self.dtype)
        self._particles()
        self._physics()
        self._passes()
        self._work_arrays()
        self._restrict_wall_rows(self.corr if self.n_corr > self.nf else None, self.ghk, self.corr_op, self.rowsum)
        self._integration()
        self._args()
        self.load([*self._probes(), self.inter, self.eos, self.health, self.diag_k, self.wallk, self.corr,
                   self.corr_op, self.grho,
                   self.ghk, self.surfk, self.shiftk, self.sumk, self.h_kernel if self.setup.variable_h else None,
                   self.shift_corr, self.shift_grad, self.shift_pack, self.shift_apply,
                   *self.clock.kernels, *self.state_vector.kernels(),
                   *(self.rowsum.kernels if self.rowsum is not None else [])])
        self.set_gravity(0.0)
        self.rates()
        self.fallbacks = int(self.flag.numpy()[: self.n].sum()) if self.corr is not None else 0

    def _particles(self) -> None:
        """Fluid then wall particles on the device, their smoothing lengths, the neighbour grid, the domain bounds."""
        setup, device, T, vec = self.setup, self.device, self.T, self.vec
        npt = numpy_dtype(self.dtype)
        K, xs, vs, pad = self._layout()
        dim, nf, nw, n, dx, hf, hval = self.dim, self.nf, self.nw, self.n, self.dx, self.hf, self.hval
        self.x = wp.array(pad(xs).astype(npt), dtype=vec, device=device)
        self.v = wp.array(pad(vs).astype(npt), dtype=vec, device=device)
        # density deviation rho - rho0 (formed in float64, then stored in the run's dtype)
        self.rho = wp.array((np.concatenate([setup.fluid_rho, np.full(nw, setup.rho0)]) - setup.rho0).astype(npt),
                            dtype=T, device=device)
        masses = np.full(n, setup.rho0 * dx**dim)
        if setup.fluid_m is not None:
            masses[:nf] = setup.fluid_m
        hs = np.full(n, hval)
        if setup.variable_h:  # h_i = h_factor (m_i / rho_i)^(1/d)
            hs[:nf] = hf * (masses[:nf] / setup.fluid_rho) ** (1.0 / dim)
        self.m = wp.array(masses.astype(npt), dtype=T, device=device)
        self.h = wp.array(hs.astype(npt), dtype=T, device=device)
        self.h_cap = 1.25 * float(hs.max())  # the grid covers R h_cap; h_i is kept below it
        self.p = wp.zeros(n, dtype=T, device=device)
        self.wall_v = wp.zeros(n, dtype=vec, device=device)
        self._wall_normals(pad)
        self.wall_depth = wp.full(n, -1.0, dtype=T, device=device)  # the linear no-slip extrapolation's depths
        self.terms = setup.terms()
        self._domain(xs, K, self.h_cap if setup.variable_h else hval)

    def _physics(self) -> None:
        self._set_physics(self.setup.alpha, self.setup.delta)

    def _passes(self) -> None:
        """Only the passes this case and these operators need."""
        kname, dim, dtype, periodic, terms = self.kname, self.dim, self.dtype, self.periodic, self.terms
        sd, sp = operator_info(self.operators["divergence"]), operator_info(self.operators["pressure_gradient"])
        visc = laplacian_info(self.operators["viscosity"])
        wall = self.params.get("wall_pairs_uncorrected", "none")
        if wall != "none" and "walls" in terms:
            self.terms = terms = terms + ("wall_divergence_uncorrected",) \
                + (("wall_gradient_uncorrected",) if wall == "both" else ())
        wall_av = self.params.get("wall_artificial_viscosity", "full")
        check_choice("wall_artificial_viscosity", wall_av, WALL_ARTIFICIAL_VISCOSITY)
        if wall_av != "full":
            why = self._not_free_slip(terms, normals=wall_av == "normal") or \
                ("has no artificial viscosity (alpha = 0)" if "artificial_viscosity" not in terms else "")
            if why:
                raise InputError(f"wall_artificial_viscosity={wall_av} takes the artificial viscosity's friction "
                                 f"off free-slip walls, but this case {why}; keep wall_artificial_viscosity=full")
            self.terms = terms = terms + (WALL_AV_TERMS[wall_av],)
        self.inter = passes.interaction_kernel(sd.name, sp.name, kname, dim, dtype, periodic, terms, visc.name)
        # a normalised viscosity Laplacian: its particle moments, one gather pass over the fluid rows
        self.momk = moment_kernel(visc.name, kname, dim, periodic, dtype, ordered=True) \
            if visc.normalised and "laminar_viscosity" in terms else None
        (self.h_kernel, self.volume_kernel, self.copy_vec, self.shift_positions,
         self.health) = elementwise.elementwise_kernels(dtype, dim, periodic)
        self.eos = elementwise.eos_kernel(dtype, self.setup.gamma)
        # the Taylor (ALE) correction of the shifted fields: only where the case shifts and the option is on
        taylor = self.setup.shifting and self.params.get("shifting_correction", "none") == "taylor"
        self.shifting_correction = "taylor" if taylor else "none"
        # a free-slip wall then keeps the fluid's Shepard velocity as its ghost (what the correction's gradient
        # reads there; nothing else reads a free-slip wall's wall_v)
        self.wallk = passes.wall_kernel(kname, dim, dtype, periodic, "gravity" in terms,
                                        self.params["no_slip_extrapolation"],
                                        free_slip_ghost=taylor and "no_slip" not in terms) if self.nw else None
        needs_grad_h = sd.needs_grad_h or sp.needs_grad_h
        # the mean-h correction matrix (Antuono's density gradient, the grad h estimate, mean-h operators that read
        # it) and, for an own-h (Lacome) operator that reads one, that of its own pair gradient with grad h
        own_B = any(s.needs_correction and s.pair_gradient == "own_h" for s in (sd, sp))
        mean_B = any(s.needs_correction and s.pair_gradient == "mean_h" for s in (sd, sp))
        self.needs_B = mean_B or "diffusion_antuono" in terms or needs_grad_h
        # at a free surface the correction falls back to the identity where Marrone's indicator lambda_min(M_i) is
        # below surface_lambda (a truncated support; inside the fluid it is about 1)
        surface = float(self.params["surface_lambda"]) > 0.0
        self.corr = correction_kernel(kname, dim, periodic, dtype, ordered=True, surface=surface) \
            if self.needs_B else None
        self.corr_op = correction_kernel(kname, dim, periodic, dtype, "own_h", True, ordered=True, surface=surface) \
            if own_B else None
        # over the walls too only where a pair term reads B_j of a wall neighbour
        self.n_corr = self.n if (mean_B or needs_grad_h) else self.nf
        self.row_sum_op = next((s.name for s in (sp, sd) if s.needs_row_sum), None)
        self.grho = gradient_kernel(AUX_GRADIENT, kname, dim, periodic, dtype, 1, ordered=True) \
            if "diffusion_antuono" in terms else None
        self.ghk = gradient_kernel(AUX_GRADIENT, kname, dim, periodic, dtype, 1, ordered=True) \
            if needs_grad_h else None
        self.shiftk = passes.shifting_kernel(kname, dim, dtype, periodic, self.setup.free_surface) \
            if self.setup.shifting else None
        # with a free surface, the surface row first: the shift's normal part is removed over its band
        self.surfk = passes.surface_indicator_kernel(kname, dim, dtype, periodic) \
            if self.setup.shifting and self.setup.free_surface else None
        # its passes: the correction matrix at the unshifted positions (with the free-surface fallback of the
        # operators: no correction where it falls back), one gradient pass over the K = dim + 1 fields (u, rho')
        self.shift_corr = correction_kernel(kname, dim, periodic, dtype, ordered=True, surface=surface) \
            if taylor else None
        self.shift_grad = gradient_kernel(AUX_GRADIENT, kname, dim, periodic, dtype, dim + 1, ordered=True) \
            if taylor else None
        self.shift_pack, self.shift_apply = elementwise.shift_correction_kernels(dtype, dim, periodic) \
            if taylor else (None, None)
        self.sumk = passes.summation_kernel(kname, dim, dtype, periodic) \
            if self.setup.density == "summation" else None
        self.diag_k = elementwise.diagnostics_kernel(dtype)

    def _work_arrays(self) -> None:
        n, device, T, vec, mat = self.n, self.device, self.T, self.vec, self.mat
        self.dv = wp.zeros(n, dtype=vec, device=device)
        self.drho = wp.zeros(n, dtype=T, device=device)
        self.bound = wp.zeros(n, dtype=T, device=device)
        self.B = wp.zeros(n if self.needs_B else 1, dtype=mat, device=device)
        self.B_op = wp.zeros(n, dtype=mat, device=device) if self.corr_op is not None else self.B
        self.flag = wp.zeros(n, dtype=wp.int32, device=device)
        self.grad_rho = wp.zeros(n if self.grho is not None else 1, dtype=vec, device=device)
        self.grad_rho2 = wp.zeros((n, 1), dtype=vec, device=device) if self.grho is not None else None
        self.grad_h = wp.zeros(n if self.ghk is not None else 1, dtype=vec, device=device)
        self.grad_h2 = wp.zeros((n, 1), dtype=vec, device=device) if self.ghk is not None else None
        self.no_vec = wp.zeros(1, dtype=vec, device=device)
        self.vol = wp.zeros(n, dtype=T, device=device)
        self.lap_n = moment_array(self.operators["viscosity"], n if self.momk is not None else 1, self.dtype,
                                  device)
        self.shift_dx = wp.zeros(n, dtype=vec, device=device)
        self.surf = wp.zeros(n if self.surfk is not None else 1, dtype=wp.int32, device=device)  # walls stay 0
        if self.shift_corr is not None:  # scratch of the Taylor correction (rewritten before it is read)
            K = self.dim + 1
            self.shift_B = wp.zeros(n, dtype=mat, device=device)
            self.shift_flag = wp.zeros(n, dtype=wp.int32, device=device)
            self.shift_f = wp.zeros((n, K), dtype=T, device=device)
            self.shift_g = wp.zeros((n, K), dtype=vec, device=device)
        self._diagnostic_arrays()
        self.rowsum = None
        if self.row_sum_op is not None:  # fluid rows with a complete support; walls and free-surface rows keep q = 0
            self.rowsum = RowSumSolver(self.row_sum_op, self.kname, self.dim, self.periodic, self.dtype, self.grid,
                                       self.x, self.h, self.vol,
                                       surface_threshold=float(self.params["row_sum_surface"]), ordered=True,
                                       rows=self.nf)
            self.rowsum.tol = float(self.params["row_sum_tol"])

    def _integration(self) -> None:
        """Clock, failure record, the state the integrator advances, the cell order and the checkpointed state."""
        params, nf, dtype, device = self.params, self.nf, self.dtype, self.device
        x, v, rho = self.x, self.v, self.rho
        self.clock = DeviceClock(dtype, device, nf, "min", float(params["cfl"]), float(params["dt_max"]), 1.1,
                                 float(params["t_end"]))
        self.failures = FailureRecord(dtype, device, nf)
        self.state_vector = StateVector(dtype, device, self.clock, [
            StateVar("x", x, v, "positions", nf, "vec", self.periodic, (self.lo, self.L)),
            StateVar("v", v, self.dv, "fields", nf, "vec"),
            StateVar("rho", rho, self.drho, "fields", nf, "scalar")])
        linear_walls = self.wallk is not None and \
            passes.NO_SLIP_EXTRAPOLATIONS[self.params["no_slip_extrapolation"]].depths
        # the arrays a step carries over (the rest is scratch, rewritten before it is read) are kept sorted by
        # cell: fluid first, then the walls, each in cell order
        self.cells = CellOrder(self.grid, {"x": (x, "vec"), "v": (v, "vec"), "rho": (rho, "scalar"),
                                           "m": (self.m, "scalar"), "h": (self.h, "scalar"), "p": (self.p, "scalar"),
                                           "wall_v": (self.wall_v, "vec"), "wall_n": (self.wall_n, "vec"),
                                           "dv": (self.dv, "vec"),
                                           "drho": (self.drho, "scalar"), "bound": (self.bound, "scalar"),
                                           **(self.rowsum.cell_arrays() if self.rowsum else {}),
                                           **({"wall_depth": (self.wall_depth, "scalar")} if linear_walls else {})},
                               split=nf)
        self.state = {"x": x, "v": v, "rho_dev": rho, "h": self.h, "m": self.m, "dv": self.dv, "drho": self.drho,
                      "bound": self.bound, "order": self.cells.order, **self.grid.list_state()}
        if self.rowsum is not None:  # the warm start of the next solve
            self.state["row_sum_q"] = self.rowsum.q
        if linear_walls:  # the wall depths, measured once (a restart keeps them)
            self.state["wall_depth"] = self.wall_depth
        self.chunk = chunk = max(1, int(params["diag_every"]))
        self.reorder_chunks = max(1, int(params["reorder_every"]) // chunk) if int(params["reorder_every"]) > 0 else 0

    def _args(self) -> None:
        """The argument structs of the neighbour passes (they hold the device arrays, which never move)."""
        T = self.T
        tensor = laplacian_info(self.operators["viscosity"]).tensor
        a = self.inter_args = passes.interaction_args(self.dtype, tensor)()
        a.nf, a.phys, a.v, a.rho, a.m, a.p, a.h = self.nf, self.phys, self.v, self.rho, self.m, self.p, self.h
        a.grad_h, a.B, a.wall_v, a.wall_n, a.grad_rho = self.grad_h, self.B_op, self.wall_v, self.wall_n, \
            self.grad_rho
        a.q = self.rowsum.q if self.rowsum is not None else self.no_vec
        a.lap_n = self.lap_n
        if self.momk is not None:
            mo = self.mom_args = moment_args(self.dtype, tensor)()
            mo.w, mo.n = self.vol, self.lap_n
        a.dv, a.drho, a.dt_bound = self.dv, self.drho, self.bound
        w = self.wall_args = passes.wall_args(self.dtype)()
        w.nf, w.phys, w.v, w.rho, w.p, w.m, w.wall_v = self.nf, self.phys, self.v, self.rho, self.p, self.m, \
            self.wall_v
        w.depth = self.wall_depth
        self._correction_args(self.vol)
        if self.grho is not None:
            g = self.grho_args = gradient_args(self.dtype)()
            g.w, g.grad_h, g.B, g.q, g.f, g.out = self.vol, self.no_vec, self.B, self.no_vec, \
                self.rho.reshape((self.n, 1)), self.grad_rho2
        s = self.shift_args = passes.shifting_args(self.dtype)()
        s.clock, s.U, s.dx, s.rho0 = self.clock.clock, T(self.setup.U_ref), T(self.dx), T(self.setup.rho0)
        s.hf = T(self.hf) if self.setup.variable_h else T(0.0)  # variable h: each particle's own spacing
        s.m, s.rho, s.h, s.surf, s.out = self.m, self.rho, self.h, self.surf, self.shift_dx
        if self.shift_corr is not None:
            c = self.shift_corr_args = correction_args(self.dtype)()
            c.w, c.grad_h, c.det_min, c.cond_max, c.lam_min, c.B, c.flag = self.vol, self.no_vec, T(1e-6), T(1e3), \
                T(float(self.params["surface_lambda"])), self.shift_B, self.shift_flag
            g = self.shift_grad_args = gradient_args(self.dtype)()
            g.w, g.grad_h, g.B, g.q, g.f, g.out = self.vol, self.no_vec, self.shift_B, self.no_vec, self.shift_f, \
                self.shift_g
        r = self.sum_args = passes.summation_args(self.dtype)()
        r.rho0, r.m, r.h, r.rho = T(self.setup.rho0), self.m, self.h, self.rho

    # ----------------------------------------------------------------------------- the right-hand side

    def rates(self) -> None:
        """Neighbours, density (summation), h, EOS, walls, corrections, then the fused interaction."""
        d, nf, n, T = self.device, self.nf, self.n, self.T
        grid, x, h = self.grid, self.x, self.h
        grid.build(x)
        if self.sumk is not None:
            self.sumk.launch(grid, x, h, self.sum_args, (0, nf))
        if self.setup.variable_h:
            wp.launch(self.h_kernel, dim=nf, inputs=[self.m, self.rho, T(self.setup.rho0), T(self.hf),
                                                     T(self.h_cap), h], device=d)
        wp.launch(self.eos, dim=nf, inputs=[self.phys, self.rho, self.p], device=d)
        if self.wallk is not None:
            self.wallk.launch(grid, x, h, self.wall_args, (nf, n))
        if self.corr is not None or self.ghk is not None or self.grho is not None or self.corr_op is not None \
                or self.momk is not None:
            wp.launch(self.volume_kernel, dim=n, inputs=[self.m, self.rho, T(self.setup.rho0), self.vol], device=d)
        if self.momk is not None:
            self.momk.launch(grid, x, h, self.mom_args, (0, nf))
        if self.corr is not None:
            self.corr.launch(grid, x, h, self.corr_args, (0, self.n_corr))
        if self.ghk is not None:
            self.ghk.launch(grid, x, h, self.gh_args, (0, n))
            wp.launch(self.copy_vec, dim=n, inputs=[self.grad_h2.reshape((n,)), self.grad_h], device=d)
        if self.corr_op is not None:
            self.corr_op.launch(grid, x, h, self.corr_op_args, (0, n))
        if self.rowsum is not None:  # warm-started from the last step's q
            self.rowsum.step(self.grad_h, self.B_op, int(self.params["row_sum_iterations"]), ROW_SUM_START_TOL)
        if self.grho is not None:
            # Antuono's term reads grad rho of fluid neighbours only
            self.grho.launch(grid, x, h, self.grho_args, (0, nf))
            wp.launch(self.copy_vec, dim=nf, inputs=[self.grad_rho2.reshape((n,)), self.grad_rho], device=d)
        self.inter.launch(grid, x, h, self.inter_args, (0, nf))

    def choose_dt(self) -> None:
        self.clock.choose(self.bound)

    def adjoint_model(self):
        """The step model of a differentiable run on this set-up (warp_sph.adjoint_run.gradient_of_run)."""
        from .adjoint import WCSPHAdjoint  # built only when a differentiable run asks

        return WCSPHAdjoint(self)

    def end_of_step(self) -> None:
        d, nf = self.device, self.nf
        if self.shiftk is not None:
            self.grid.build(self.x)
            if self.surfk is not None:
                self.surfk.launch(self.grid, self.x, self.h, self.shift_args, (0, nf))
            self.shiftk.launch(self.grid, self.x, self.h, self.shift_args, (0, nf))
            if self.shift_corr is None:
                wp.launch(self.shift_positions, dim=nf, inputs=[self.x, self.shift_dx, self.lo, self.L], device=d)
            else:  # f_i <- f_i + grad f_i . d_i (u, rho') where B_i is well-posed, then x_i <- x_i + d_i
                n, grid, x, h = self.n, self.grid, self.x, self.h
                wp.launch(self.volume_kernel, dim=n, inputs=[self.m, self.rho, self.T(self.setup.rho0), self.vol],
                          device=d)
                self.shift_corr.launch(grid, x, h, self.shift_corr_args, (0, nf))
                wp.launch(self.shift_pack, dim=n, inputs=[nf, self.v, self.rho, self.wall_v, self.shift_f], device=d)
                self.shift_grad.launch(grid, x, h, self.shift_grad_args, (0, nf))
                wp.launch(self.shift_apply, dim=nf, inputs=[x, self.shift_dx, self.lo, self.L, self.shift_g,
                                                            self.shift_flag, self.v, self.rho], device=d)
        f = self.failures
        lo, hi = (float(self.params.get(k, v)) - 1.0 for k, v in (("fail_density_below", 0.5),
                                                                    ("fail_density_above", 2.0)))
        wp.launch(self.health, dim=nf, inputs=[self.T(self.setup.rho0), self.T(lo), self.T(hi), self.dom_lo,
                                               self.dom_hi, self.x, self.v, self.rho, self.clock.clock,
                                               self.clock.counter, *f.arrays], device=d)
        if self.rowsum is not None:
            self.rowsum.check(self.clock, f, nf)

    # -------------------------------------------------------------------------------- what is reported

    def fields(self) -> dict:
        """The fluid fields in the set-up's particle order."""
        nf, dim, setup = self.nf, self.dim, self.setup
        order = self.cells.order_numpy()
        f = {"x": self.x.numpy()[:nf, :dim], "velocity": self.v.numpy()[:nf, :dim],
             "density_deviation": self.rho.numpy()[:nf], "mass": self.m.numpy()[:nf],
             "smoothing_length": self.h.numpy()[:nf]}
        out = {k: self.cells.to_user(a.astype(np.float64), order) for k, a in f.items()}
        dev = out.pop("density_deviation")
        out["density"] = setup.rho0 + dev
        # the equation of state of the fields' own density (the device's p is that of the last rate evaluation)
        out["pressure"] = self.tait_B * np.expm1(setup.gamma * np.log1p(dev / setup.rho0)) + setup.p_bg
        return out

    def passes(self) -> list:
        return (["summation density"] if self.sumk else []) + (["h from volume"] if self.setup.variable_h else []) \
            + ["eos"] + (["walls"] if self.wallk else []) + (["correction matrix"] if self.corr else []) \
            + (["grad h"] if self.ghk else []) + (["correction matrix (own h)"] if self.corr_op else []) \
            + (["row-sum correction"] if self.rowsum else []) + (["density gradient"] if self.grho else []) \
            + (["laplacian moment"] if self.momk else []) + ["interaction"] \
            + (["surface indicator"] if self.surfk else []) + (["shifting"] if self.shiftk else []) \
            + (["shift correction (taylor)"] if self.shift_corr else [])

    def summary(self, res) -> dict:
        pairs = self.fluid_pairs(res)
        return {"cell_sorts": self.cells.sorts, "dim": self.dim, "terms": list(self.terms), "passes": self.passes(),
                "term_references": {t: TERMS[t].reference for t in self.terms if TERMS[t].reference},
                "pairs": pairs, "wall_particles": self.nw, "correction_fallbacks": self.fallbacks, "h": self.hval,
                "c0": self.setup.c0, "allow_pairing": bool(self.params["allow_pairing"]),
                "shifting_correction": self.shifting_correction,
                "periodic": list(self.periodic), "neighbour_list": self.grid.list_summary()}


def build(case, params: dict, ops: dict) -> WCSPHSolver:
    return WCSPHSolver(case, params, ops)
