# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The neighbour list: per particle, the neighbours within (1 + skin) search radii, filled on the device.

:class:`NeighbourGrid` is the neighbour search every pass receives: a cell grid (:mod:`.grid`) and, with a skin,
a list refilled (with the grid) only when a particle has moved by half the skin since the last fill; while the
list is fresh, a grid build costs a few empty launches. A list that would not fit falls back to the grid walk
(:class:`ListDoesNotFit` names the sizes)."""

import math
import warnings

import numpy as np
import warp as wp

from ..base.errors import InputError
from ..base.launch import launch_gather, when
from ..base.types import warp_types
from .cells import CellGrid
from .grid import CELL_DIVISIONS, MAX_CELLS, SEARCHES, free_memory, neighbour_context, shifted_context
from .hashgrid import HashGridCells
from .list_kernels import list_kernels

#: the list's fill split over CPU threads in this many pieces per thread, dealt round-robin (its work is where
#: the fluid is in the grid's point order: two contiguous halves took 0.98 and 0.52 ms in the dam break)
FILL_INTERLEAVE = 4


#: the most entries along one axis of the neighbour list, a 2-D array (slot, particle): Warp indexes an array's
#: axes with int32 and keeps their byte strides in int32, so the particles (rows of 4-byte slots) must stay below
#: 2^29; the whole list may hold more than 2^31 slots. A larger one falls back to grid queries
LIST_MAX_AXIS = 2**29


#: neighbour list rows: capacity = this times the densest row at set-up, + 4 (a longer row queries the grid)
LIST_CAPACITY_FACTOR = 1.5


#: a chunked HashGrid's drift bound is counted in quanta of 1 / DRIFT_QUANTA of the smallest cell width
DRIFT_QUANTA = 4096


class ListDoesNotFit(InputError):
    """The neighbour list of this set would not fit (int32 slot indices, or the device's free memory)."""


class NeighbourGrid:
    """A cell grid sized for one particle set and one search radius, with its loop context. ``search`` is how the
    candidates are found: "hashgrid" (the default: Warp's ``wp.HashGrid``) or "cells" (the library's own counting sort,
    gated on the device between list refills); both give the same pairs in the same order (warp_sph.neighbours.grid).
    With a skin > 0 the passes iterate a neighbour list; where that list would not fit (2^29 particles or more, or more
    than half of the device's free memory) the grid is built without one and queried instead (the same pairs),
    ``list_fallback`` says why and a warning is issued."""

    def __init__(self, positions_wp, dim: int, radius: float, support: float, box, periodic, dtype: str,
                 device: str, extent=None, skin: float = 0.0, capacity_factor: float = LIST_CAPACITY_FACTOR,
                 cell_divisions: int = CELL_DIVISIONS, search: str = SEARCHES[0]):
        if search not in SEARCHES:
            raise InputError(f"unknown neighbour search {search!r}: choose one of {', '.join(SEARCHES)}")
        self.search = search
        self.divisions = max(1, int(cell_divisions))
        try:
            self._setup(positions_wp, dim, radius, support, box, periodic, dtype, device, extent, skin,
                        capacity_factor)
            self.list_fallback = None
        except ListDoesNotFit as e:
            divisions = self.divisions
            self.__dict__.clear()  # nothing of the list stays allocated
            self.divisions, self.search = divisions, search
            self._setup(positions_wp, dim, radius, support, box, periodic, dtype, device, extent, 0.0,
                        capacity_factor)
            self.list_fallback = f"{e}; the grid is queried instead (the same pairs, without the list's speed-up)"
            warnings.warn(self.list_fallback, stacklevel=2)

    def _setup(self, positions_wp, dim, radius, support, box, periodic, dtype, device, extent, skin,
               capacity_factor) -> None:
        self.dim = dim
        self.dtype = dtype
        self.device = device
        self.periodic = tuple(periodic)
        self.radius = float(radius)
        self.skin = float(skin)
        if not self.skin >= 0.0:
            raise InputError(f"neighbour list skin {skin!r} must be >= 0 (a fraction of the search radius; 0: no "
                             f"list)")
        self.listed = self.skin > 0.0
        T, vec, _ = warp_types(dtype)
        radius = self.radius * (1.0 + self.skin)  # the cells (and the periodic check) cover the list's radius
        n = positions_wp.shape[0]
        cell = np.ones(3)
        dims = [1, 1, 1]
        lengths = np.ones(3)
        if extent is None:
            p = positions_wp.numpy()
            extent = np.stack([p[:, :dim].min(axis=0), p[:, :dim].max(axis=0)], axis=1)
        bounded = []
        div = self.divisions
        for a in range(dim):
            if self.periodic[a]:
                L = float(box[a][1] - box[a][0])
                if not L > 2.0 * self.radius:
                    raise InputError(
                        f"periodic axis {a}: box length {L:.6g} must exceed twice the kernel support "
                        f"(2 R h_max = {2 * self.radius:.6g}) for the minimum image to be unique; use a larger box "
                        f"or a smaller h")
                if not L > 2.0 * radius:  # long enough for the grid, not for the list's radius: the grid
                    raise ListDoesNotFit(f"neighbour list: periodic axis {a} of length {L:.6g} is not longer than "
                                         f"twice the list's radius R h_max (1 + skin) = {2 * radius:.6g} (the "
                                         f"minimum image would not be unique)")
                lengths[a] = L
                dims[a] = max(1, int(math.floor(L / radius)))
                if div > 1 and int(math.floor(L * div / radius)) >= 2 * div + 1:
                    dims[a] = int(math.floor(L * div / radius))
                cell[a] = L / dims[a]
            else:
                cell[a] = radius / div
                bounded.append(a)
        # bounded axes: enough cells to cover the extent plus one padding cell each side
        while True:
            for a in bounded:
                lo, hi = extent[a]
                dims[a] = int(math.floor(hi / cell[a]) - math.floor(lo / cell[a])) + 3
            if int(np.prod(dims)) <= max(MAX_CELLS, 8 * n) or not bounded:
                break
            for a in bounded:
                cell[a] *= 2.0
        self.dims = tuple(int(d) for d in dims)
        self.cell = cell
        self._always = wp.ones(1, dtype=wp.int32, device=device)  # the build's gate where it runs every time
        ctx = self._make_cells(n)
        ctx.dims = wp.vec3i(*self.dims)
        ctx.inv_cell = vec(*(1.0 / cell))
        # with a list the grid is rebuilt only with the list (below): its points may then have moved by up to
        # skin r / 2 since, so a query (a row over the list's capacity) reaches that much farther
        reach = self.radius * (1.0 + 0.5 * self.skin)
        ctx.query_radius = T(max(reach / cell[a] for a in range(dim)))
        ctx.box_len = vec(*lengths)
        ctx.support = T(support)
        # no list: one-element placeholders (a struct's arrays must be arrays: a wp.Tape walks them for adjoints)
        ctx.count = wp.zeros(1, dtype=wp.int32, device=device)
        ctx.nbr = wp.zeros((1, 1), dtype=wp.int32, device=device)
        ctx.cap = 0
        ctx.drift = wp.zeros(1, dtype=wp.int32, device=device)
        ctx.drift_quantum = T(1.0 / DRIFT_QUANTA)
        self._inv_cmin = T(DRIFT_QUANTA / float(min(cell[a] for a in range(dim))))
        self.chunked = False
        self.context = ctx
        self.n = n
        self.row_split = n  # rows at or above it list only the particles below it (restrict_rows; n: none)
        if self.listed:
            self._make_list(positions_wp, T(max(radius / cell[a] for a in range(dim))), radius, capacity_factor)

    def _make_cells(self, n: int):
        """The grid of the chosen search (its arrays in a new loop context, the rest of which _setup fills)."""
        device = self.device
        ctx = neighbour_context(self.dtype)()
        if self.search == "hashgrid":
            self.cells = HashGridCells(n, self.dims, self.dtype, device)
            ctx.grid = self.cells.id
            ctx.cell_start = wp.zeros(1, dtype=wp.int32, device=device)  # (unused: one-element placeholders)
            ctx.cell_ids = wp.zeros(1, dtype=wp.int32, device=device)
        else:
            self.cells = CellGrid(n, int(np.prod(self.dims)), self.dtype, device)
            ctx.grid = wp.uint64(0)
            ctx.cell_start = self.cells.cell_start
            ctx.cell_ids = self.cells.cell_ids
        return ctx

    # ------------------------------------------------------------------ the neighbour list (skin > 0)
    #
    # Every j with |x_i - x_j| < (1 + skin) r at the list's build, r = R h_max the search radius: while no particle
    # has moved by more than skin r / 2 since, every pair with r_ij < r is in it. build() checks that on the device
    # each step (minimum image) and refills the list only when it fails (a flag read by the fill kernel: no host
    # synchronisation, nothing the host must know); CellOrder.apply() invalidates it (the slots move). The loop
    # still tests r_ij < R max(h_i, h_j) for every listed j, so the pairs are those of the grid query; only their
    # summation order differs (the list's order is the query's at the build). A row longer than the capacity
    # (set from the densest row at set-up times capacity_factor) is not stored: that particle queries the grid,
    # so the capacity only affects speed. The grid itself is rebuilt only with the list, grid and fill skipped
    # together while the flag is down (launch.when: on the CPU a sub-plan of the recorded step that its replay
    # runs after reading the flag; the grid's build was ~15 % of a listed CPU step, the idle fill's hand-off to a
    # second thread another ~5 %): between refills the grid's points are where the list was filled, within skin
    # r / 2 of where they are, and its queries reach that much farther (query_radius). On CUDA the build's and
    # the fill's kernels are launched every step and return at once while the flag is down (or, with
    # WARP_SPH_CUDA_CONDITIONAL=1, sit in a conditional node of the captured chunk).

    def _make_list(self, positions_wp, fill_query_radius, list_radius: float, capacity_factor: float) -> None:
        T, vec, _ = warp_types(self.dtype)
        n, device = self.n, self.device
        self._list_k = list_kernels(self.dtype, self.periodic, self.search == "hashgrid")
        self._fill_query = fill_query_radius
        self._list_r2 = T(list_radius * list_radius)
        self._half_skin2 = T((0.5 * self.skin * self.radius) ** 2)
        self._x_ref = wp.zeros(n, dtype=vec, device=device)
        if self.search == "hashgrid":  # where the HashGrid was built, and where (and its drift) at the last fill
            self._x_grid = wp.zeros(n, dtype=vec, device=device)
            self._x_fill_grid = wp.zeros(n, dtype=vec, device=device)
            self._drift_fill = wp.zeros(1, dtype=wp.int32, device=device)
        self._stale = wp.ones(1, dtype=wp.int32, device=device)
        self.rebuilds = wp.zeros(1, dtype=wp.int32, device=device)  # list refills since set-up (device counter)
        ctx = self.context
        ctx.count = wp.zeros(n, dtype=wp.int32, device=device)
        self._build_grid(positions_wp)
        self._fill(positions_wp)  # counts only (cap 0), to size the rows
        densest = int(ctx.count.numpy().max()) if n else 0
        cap = max(1, int(math.ceil(capacity_factor * densest)) + 4)
        if max(n, cap) >= LIST_MAX_AXIS:
            raise ListDoesNotFit(f"neighbour list: {n} particles x {cap} slots per row exceed the int32 indexing "
                                 f"of the list (pass neighbour_skin=0 to ask for grid queries)")
        free = free_memory(device)
        if free is not None and 4 * n * cap > 0.5 * free:
            raise ListDoesNotFit(f"neighbour list: {n} particles x {cap} slots per row take {4 * n * cap / 2**30:.1f} "
                                 f"GiB, more than half of the {free / 2**30:.1f} GiB free on "
                                 f"{wp.get_device(device).name} (pass neighbour_skin=0 to ask for grid queries)")
        ctx.cap = cap
        # CUDA: slot k of consecutive particles contiguous (coalesced); CPU: a particle's row contiguous
        if wp.get_device(device).is_cuda:
            ctx.nbr = wp.zeros((cap, max(1, n)), dtype=wp.int32, device=device)
        else:
            ctx.nbr = wp.zeros((max(1, n), cap), dtype=wp.int32, device=device).transpose()
        self._fill_at(positions_wp)

    def _fill(self, positions_wp) -> None:
        if self.listed and self.search == "hashgrid":  # (gated: the grid the rows are filled from, for restores)
            wp.launch(self._list_k[5], dim=self.n, inputs=[self._stale, self._x_grid, self.context.drift,
                                                           self._x_fill_grid, self._drift_fill], device=self.device)
        # interleaved pieces: the fill's work (the fluid's rows) sits in part of the grid's point order
        launch_gather(self._list_k[1], self.n, [self.context, positions_wp, self._fill_query, self._list_r2,
                                                self._x_ref, self._stale, self.row_split], self.device, shifted_context,
                      interleave=FILL_INTERLEAVE)

    def _fill_at(self, positions_wp) -> None:
        """The grid of these positions and every row filled from them, the flag left down (set-up, restore)."""
        self._build_grid(positions_wp)
        self._mark_stale()
        self._fill(positions_wp)
        self._stale.zero_()

    def restrict_rows(self, split: int) -> None:
        """With a list: the rows of the particles at or above ``split`` keep only the neighbours below it (a
        solver's walls, sorted behind the fluid, whose rows only the wall pass reads, and only for their fluid
        neighbours: most wall rows are then empty). A pass over those rows must say it reads only such
        neighbours (GatherKernel.below_split_only; others are refused at launch). The list is refilled at the next
        build. Without a list: nothing (grid queries find every neighbour)."""
        if self.listed and int(split) != self.row_split:
            self.row_split = int(split)
            self._mark_stale()

    def list_state(self) -> dict:
        """The list's part of a run's state (checkpointed and kept with the last good state): the positions it was
        filled at; with a HashGrid on CUDA (built once per chunk: chunk_start) also where the grid it was filled
        from had been built and its drift bound then. Empty without a list."""
        if not self.listed:
            return {}
        out = {"neighbour_list_x_ref": self._x_ref}
        if self._keeps_fill_grid:
            out.update(neighbour_list_x_grid=self._x_fill_grid, neighbour_list_drift=self._drift_fill)
        return out

    def refill_at_reference(self) -> None:
        """After a restore: the list as it was filled, rebuilt from its reference positions (a fill from them,
        from the grid it was filled from: the grid of those positions, or for a chunked HashGrid the grid and the
        drift bound of that fill), so that a restart continues bit for bit. A drift of -1 (a checkpoint written
        without them) falls back to the grid of the reference positions."""
        if not self.listed:
            return
        if not self._keeps_fill_grid or int(self._drift_fill.numpy()[0]) < 0:
            self._fill_at(self._x_ref)
            return
        self._build_grid(self._x_fill_grid)
        wp.copy(self.context.drift, self._drift_fill)
        self._mark_stale()
        self._fill(self._x_ref)
        self._stale.zero_()

    def invalidate(self, positions_wp=None) -> None:
        """The slots were permuted (or the positions moved arbitrarily): refill the list at the next build. A
        chunked HashGrid (chunk_start) names slots too: it is rebuilt now from `positions_wp`, the permuted
        positions (CellOrder.apply passes them)."""
        self._mark_stale()
        if self.chunked:
            if positions_wp is None:
                raise RuntimeError("a chunked HashGrid's slots changed: pass the positions to invalidate()")
            self._build_grid(positions_wp)

    @property
    def _keeps_fill_grid(self) -> bool:
        # the grid a fill read is part of the state where the HashGrid may be older than the fill (CUDA: chunked)
        return self.listed and self.search == "hashgrid" and not wp.get_device(self.device).is_cpu

    def _mark_stale(self) -> None:
        if self.listed:
            wp.launch(self._list_k[3], dim=1, inputs=[self._stale], device=self.device)

    def list_summary(self):
        """The list's skin (fraction of the search radius), row capacity, refills since set-up and rows over
        capacity now (these query the grid); None without a list, {"skin": 0.0, "fallback": why} where the list
        asked for did not fit. Reads the device."""
        if not self.listed:
            return {"skin": 0.0, "fallback": self.list_fallback} if self.list_fallback else None
        count = self.context.count.numpy()
        return {"skin": self.skin, "capacity": int(self.context.cap), "rebuilds": int(self.rebuilds.numpy()[0]),
                "rows_over_capacity": int((count > self.context.cap).sum())}

    def _build_grid(self, positions_wp, flag=None) -> None:
        """The cells of these positions; with a flag, only where flag[0] != 0 (on the device: no host read). A
        HashGrid's build (ungated) also keeps the positions it was built at and zeroes the drift bound."""
        self.cells.build(self._always if flag is None else flag, self.context, positions_wp)
        if self.listed and self.search == "hashgrid":
            wp.copy(self._x_grid, positions_wp)
            self.context.drift.zero_()

    def chunk_start(self, positions_wp, force: bool = False) -> None:
        """Called by a run loop's solver before each chunk of steps (eagerly, outside its recorded graph). With the
        HashGrid and a list on CUDA, where Warp's build can be neither gated by a device flag nor put in a
        conditional graph node, the grid is then built here, once per chunk, instead of every step: within the
        chunk every step bounds, on the device, how far a particle has moved since (``drift``, rounded up), and the
        list's refills and the rows over its capacity query that much farther (the same pairs: the test
        r < R max(h_i, h_j) is on the current positions). Elsewhere nothing: the CPU skips the build between
        refills (launch.when) and the own cells gate it (force: chunked on the CPU too, for tests)."""
        if not (self.listed and self.search == "hashgrid") or (wp.get_device(self.device).is_cpu and not force):
            return
        self.chunked = True
        self._build_grid(positions_wp)

    def build(self, positions_wp) -> None:
        """(Re)build the cell lists for the current positions; with a skin, refill the neighbour list and rebuild
        the grid only where a particle has moved by more than half of it (no host synchronisation)."""
        if not self.listed:
            self._build_grid(positions_wp)
            return
        check, _, reset = self._list_k[:3]
        wp.launch(check, dim=self.n, inputs=[positions_wp, self._x_ref, self.context.box_len, self._half_skin2,
                                             self._stale], device=self.device)
        if self.chunked:  # (CUDA, HashGrid: built at the chunk's start; its queries reach the drift farther)
            wp.launch(self._list_k[4], dim=self.n, inputs=[positions_wp, self._x_grid, self.context.box_len,
                                                           self._inv_cmin, self.context.drift], device=self.device)
            when(self._stale, lambda: self._fill(positions_wp))
        elif self.search == "hashgrid" and not wp.get_device(self.device).is_cpu:
            # on CUDA Warp's build can be neither gated by the flag nor put in a conditional node: every step
            self._build_grid(positions_wp)
            when(self._stale, lambda: self._fill(positions_wp))
        else:
            when(self._stale, lambda: self._refill(positions_wp))  # only when stale (the fill gates itself too)
        wp.launch(reset, dim=1, inputs=[self._stale, self.rebuilds], device=self.device)

    def _refill(self, positions_wp) -> None:
        self._build_grid(positions_wp, self._stale)
        self._fill(positions_wp)
