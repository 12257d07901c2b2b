"""What the particle schemes of a tank with Adami walls share: :class:`TankSolver` (wcsph, and sph_ale, which runs
the wcsph cases): the particle layout, the domain bounds and neighbour grid, the constants struct, the correction
arguments, the gravity ramp, the cell-order sorting on absolute chunk numbers, the diagnostics row and the
pressure probes."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sph.plugin import (Monitor, NeighbourGrid, Solver, blocks, correction_args, get_kernel, gradient_args, init,
                             numpy_dtype, pair_counts, resolve_device, resolve_dtype, warp_types)

from .elementwise import column_histogram_kernel, probe_args, probe_kernel
from .physics import physics_struct, tank_dimensions

#: the row-sum correction of operators that read it (lacome_consistent) is solved to ROW_SUM_START_TOL at set-up;
#: then every right-hand side runs `row_sum_iterations` CG iterations warm-started from the last q, and a row
#: residual max |rho_i| h_i above `row_sum_tol` fails the run. Rows whose Shepard sum is below `row_sum_surface`
#: (a free surface) are left free, walls keep q = 0. Per dtype: float32 cannot reach 1e-10 (a lattice's row sums
#: are zero to ~1e-7 there, and iterating on them only amplified the round-off: |q| 3e7 on the Taylor-Green lattice)
ROW_SUM_START_TOL = {"float64": 1e-10, "float32": 1e-5}


#: the wall strip of the dam break's water depth at the left wall, as a fraction of the initial fluid's width: at a
#: free-slip wall the surface leaves the wall level (dh/dx = 0 there by symmetry), so the strip's mean depth is
#: the depth at the wall to O(strip^2), and it sees several columns of particles, not the one that touches the wall
WALL_STRIP = 0.1


#: the accuracy monitors' bounds (docs/monitors.md says where each comes from): mass and momentum drift (relative,
#: per dtype: round-off), mechanical energy growth (relative to the energy scale), the Mach number and the density's
#: relative deviation (weak compressibility: c0 >= 10 U keeps it near 1 %; an impact's water hammer reaches U / c0)
MASS_DRIFT = {"float64": 1e-10, "float32": 1e-4}
MOMENTUM_DRIFT = {"float64": 1e-8, "float32": 1e-3}
ENERGY_GROWTH = 0.05
MACH_BOUND = 0.5
DENSITY_BOUND = 0.2
#: how far beyond a wall's inner face (in dx) a fluid centre is through the wall (the first wall layer's centres
#: sit dx / 2 beyond it; a centre sliding along the face dips a little past it)
PENETRATION = 0.25


class TankSolver(Solver):
    """What the particle schemes of a tank with Adami walls share (wcsph, and sph_ale, which runs its cases): the
    gravity ramp, the cell-order sorting on absolute chunk numbers, the failing particle's set-up number and the
    diagnostics row. A subclass names the argument structs that carry the constants (``phys_holders``) and may add
    to the row (``extra_record``)."""

    #: attribute names of the argument structs holding ``phys`` (updated when gravity ramps)
    phys_holders = ("wall_args",)

    def __init__(self, case, params: dict, ops: dict):
        """The construction every tank scheme goes through, in this order; a subclass gives the steps (``_prepare``,
        ``_particles``, ``_physics``, ``_passes``, ``_work_arrays``, ``_integration``, ``_args``, ``_pipelines``) and
        may add to what is compiled (``_extra_kernels``) and to the passes that read wall rows
        (``_passes_over_walls``)."""
        init()
        super().__init__(case, params, ops, resolve_device(params["device"]), resolve_dtype(params["dtype"]),
                         params["integrator"])
        self.setup = case.setup(params)
        self.T, self.vec, self.mat = warp_types(self.dtype)
        self._prepare()
        self._particles()
        self._physics()
        self._passes()
        self._work_arrays()
        self._restrict_wall_rows(*self._passes_over_walls())
        self._integration()
        self._args()
        self._pipelines()
        self.load([*self._probes(), *self.rhs.kernels(), *self.step_end.kernels(), self.diagnostics,
                   *self._extra_kernels(), *self.clock.kernels, *self.state_vector.kernels()])
        self.set_gravity(0.0)
        self.rates()
        self.fallbacks = int(self.flag.numpy()[: self.n].sum()) if self.correction is not None else 0

    def _prepare(self) -> None:
        """Scheme-specific checks and settings before the particles are laid out (default: nothing)."""

    def _passes_over_walls(self) -> tuple:
        """The passes (None where not built) that run over the wall rows besides the wall pass."""
        return (self.correction, self.grad_h_pass, self.correction_own_h, self.rowsum)

    def _extra_kernels(self) -> list:
        """Kernels launched outside the pipelines, to compile before the run (default: none)."""
        return []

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
                                  extent=extent, skin=float(self.params["neighbour_skin"]),
                                  cell_divisions=int(self.params["cell_divisions"]),
                                  search=str(self.params["neighbour_search"]))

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
        c = self.correction_args = correction_args(self.dtype)()
        c.w, c.grad_h, c.det_min, c.cond_max, c.lam_min, c.B, c.flag = w, self.no_vec, T(1e-6), T(1e3), lam, \
            self.B, self.flag
        if self.correction_own_h is not None:
            c = self.correction_own_h_args = correction_args(self.dtype)()
            c.w, c.grad_h, c.det_min, c.cond_max, c.lam_min, c.B, c.flag = w, self.grad_h, T(1e-6), T(1e3), lam, \
                self.B_op, self.flag
        if self.grad_h_pass is not None:
            g = self.grad_h_args = gradient_args(self.dtype)()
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
        self.grid.chunk_start(self.x)  # (CUDA, HashGrid, a list: the grid of this chunk)

    def _diagnostic_arrays(self) -> None:
        """The per-block partial sums of the diagnostics and the dam break's gauges: the floor rows and the wall
        column of the initial fluid (its front on the floor and residual column height; harmless elsewhere), a
        histogram of the wall column's heights in bins of dx / 2 (the bottom-connected column height), and the
        wall strip: the first WALL_STRIP of the initial fluid's width (x from its left edge), whose fluid volume
        over its area in the other directions (its width times the fluid's extent in z) is the water depth at the
        left wall."""
        self.diag_parts = wp.zeros((blocks(self.nf), 17), dtype=wp.float64, device=self.device)
        x0, vec, big = self.setup.fluid_x, self.vec, 1e30
        box = self.setup.container if self.setup.container is not None else np.array([[-big, big]] * self.dim)
        box = np.where(np.isfinite(box), box + np.array([-1.0, 1.0]) * PENETRATION * self.dx, np.sign(box) * big)
        self.c_lo = vec(*(list(box[:, 0]) + [-big] * (3 - self.dim)))
        self.c_hi = vec(*(list(box[:, 1]) + [big] * (3 - self.dim)))
        obs = self.setup.obstacles
        pad = [[-big, big]] * (3 - self.dim)
        inset = PENETRATION * self.dx  # (a solid box's faces moved inwards by as much)
        self.o_lo = wp.array([vec(*(list(b[:, 0] + inset) + [p[0] for p in pad])) for b in obs], dtype=vec,
                             device=self.device)
        self.o_hi = wp.array([vec(*(list(b[:, 1] - inset) + [p[1] for p in pad])) for b in obs], dtype=vec,
                             device=self.device)
        self.diag_floor = float(x0[:, 1].min()) + 2.5 * self.dx if self.dim > 1 else 0.0
        self.diag_col = float(x0[:, 0].min()) + 1.0 * self.dx
        edge = float(x0[:, 0].min()) - 0.5 * self.dx
        width = WALL_STRIP * (float(x0[:, 0].max()) + 0.5 * self.dx - edge)
        self.strip_x = edge + width
        self.strip_area = width * (float(np.ptp(x0[:, 2])) + self.dx if self.dim > 2 else 1.0)
        self.col_bin = 0.5 * self.dx
        top = float(x0[:, 1].max()) if self.dim > 1 else 0.0
        self.col_hist = wp.zeros(int(top / self.col_bin) + 8, dtype=wp.int32, device=self.device)
        self.col_hist_k = column_histogram_kernel(self.dtype)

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

    def monitors(self) -> list:
        """The tank schemes' accuracy monitors (docs/monitors.md): mass; the mechanical energy where nothing feeds
        it (no moving wall, no body force along a periodic axis: a viscous, dissipative scheme may only lose it);
        momentum where nothing changes it (no walls, no body force, no Taylor-corrected shifting); the Mach number;
        the density's range; particles through a wall where the case declares its container."""
        setup, dt = self.setup, self.dtype
        m = self.m.numpy()[: self.nf].astype(np.float64)
        x0, g = setup.fluid_x, self.g_full[: self.dim]
        out = [Monitor("mass", "mass", "drift", MASS_DRIFT[dt], f"the masses' sum is conserved (round-off in {dt})")]
        moving = setup.wall_v is not None and np.any(setup.wall_v != 0)
        driven = any(g[a] != 0 for a in range(self.dim) if setup.periodic[a])
        if not moving and not driven:
            span = float(np.abs(g) @ np.ptp(x0, axis=0)) * float(m.sum())
            ke0 = 0.5 * float(m @ np.sum(self.v.numpy()[: self.nf].astype(np.float64) ** 2, axis=1))
            out.append(Monitor("energy", "energy", "growth", ENERGY_GROWTH,
                               "no energy input: kinetic + potential may only fall (relative to the initial kinetic "
                               "energy plus m |g| times the fluid's extent)", scale=ke0 + span or 1.0))
        taylor = setup.shifting and self.params.get("shifting_correction", "none") != "none"
        if self.nw == 0 and not np.any(g) and not taylor:
            out.append(Monitor("momentum", "momentum", "drift", MOMENTUM_DRIFT[dt],
                               f"no walls, no body force, no Taylor-corrected shifting: momentum is conserved "
                               f"(round-off in {dt})",
                               scale=float(m.sum()) * setup.U_ref))
        out.append(Monitor("mach", "mach", "above", MACH_BOUND, "weak compressibility needs |u| << c0"))
        out.append(Monitor("density", "density_variation", "above", DENSITY_BOUND,
                           "weak compressibility: |rho - rho0| / rho0 stays small (c0 >= 10 U gives ~1 %)"))
        if setup.container is not None:
            out.append(Monitor("wall_penetration", "through_walls", "above", 0.0,
                               f"a fluid centre more than {PENETRATION:g} dx beyond a wall's inner face",
                               particle="through_walls_slot"))
        return out

    def extra_record(self, row: dict) -> None:
        """Add scheme-specific diagnostics to a row (default: nothing)."""

    def _probes(self) -> list:
        """The pressure gauges the case names (setup.probes): their kernel (to load with the scheme's), or []."""
        names = list(self.setup.probes)
        self.probe_names = names
        self.probe_pass = None
        if not names:
            return []
        pts = np.zeros((len(names), 3))
        pts[:, : self.dim] = np.stack([self.setup.probes[k] for k in names])
        self.probe_x = wp.array(pts.astype(numpy_dtype(self.dtype)), dtype=self.vec, device=self.device)
        self.probe_out = wp.zeros(len(names), dtype=wp.float64, device=self.device)
        self.probe_pass = probe_kernel(self.kname, self.dim, self.dtype, self.periodic)
        a = self.probe_args = probe_args(self.dtype)()
        a.p, a.m, a.rho, a.nf, a.rho0, a.out = self.p, self.m, self.rho, self.nf, self.T(self.setup.rho0), \
            self.probe_out
        return [self.probe_pass]

    def _record_probes(self, row: dict) -> None:
        if self.probe_pass is None:
            return
        self.probe_pass.launch(self.grid, self.probe_x, self.x, self.h, self.probe_args)
        for name, v in zip(self.probe_names, self.probe_out.numpy()):
            row[f"pressure_{name}"] = float(v)

    def _field_arrays(self) -> dict:
        """The per-particle device arrays reported as fields (a scheme adds its own)."""
        return {"x": self.x, "velocity": self.v, "density_deviation": self.rho, "mass": self.m,
                "smoothing_length": self.h}

    def dimensions(self) -> dict:
        return tank_dimensions(self.dim)

    def fields(self) -> dict:
        """The fluid fields in the set-up's particle order; the pressure from the fields' own density (the
        device's p is that of the last rate evaluation)."""
        nf, dim, setup = self.nf, self.dim, self.setup
        order = self.cells.order_numpy()
        out = {}
        for k, a in self._field_arrays().items():
            v = a.numpy()[:nf]
            out[k] = self.cells.to_user((v[:, :dim] if v.ndim == 2 else v).astype(np.float64), order)
        dev = out.pop("density_deviation")
        out["density"] = setup.rho0 + dev
        out["pressure"] = self.tait_B * np.expm1(setup.gamma * np.log1p(dev / setup.rho0)) + setup.p_bg
        return out

    def record(self) -> dict:
        """Reduced on the device in float64 per block of particles; the host reads 12 numbers per block."""
        wp.launch(self.diagnostics, dim=self.diag_parts.shape[0], inputs=[self.nf, self.x, self.v, self.rho, self.m,
                                                                     self.diag_floor, self.diag_col,
                                                                     self.setup.rho0, self.strip_x, 1.0 / self.dx,
                                                                     self.c_lo, self.c_hi, self.o_lo, self.o_hi,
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
        # for the accuracy monitors: the mechanical energy (kinetic + potential), the fastest particle against the
        # speed of sound, the density's largest deviation, the particles through a wall (and one of them)
        mx = [math.fsum(P[:, 12 + a]) for a in range(3)]
        row["energy"] = row["kinetic_energy"] - sum(self.g_full[a] * mx[a] for a in range(3))
        row["mach"] = row["max_velocity"] / self.setup.c0
        row["density_variation"] = max(rho0 - row["density_min"], row["density_max"] - rho0) / rho0
        row["through_walls"] = float(P[:, 15].sum())
        row["through_walls_slot"] = float(P[:, 16].max())
        row["momentum"] = math.sqrt(sum(row[k] ** 2 for k in ("momentum_x", "momentum_y", "momentum_z")))
        self._record_probes(row)
        self.extra_record(row)
        if self.rowsum is not None:  # the row residual max |rho_i| h_i the last step's iterations left
            row["row_sum_residual"] = self.rowsum.residual()
        return row
