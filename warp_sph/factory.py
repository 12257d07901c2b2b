# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The kernel factory: the only place that creates neighbour-loop ``wp.kernel``s.

One kernel per (operator, smoothing kernel, dimension, periodic axes, dtype, options), memoised,
each in its own content-addressed module (``module="unique"``) so that a scene compiles exactly the
variants it launches and the kernel cache keys on the variant. Optional terms are gated with
``wp.static``: the grad h term, the correction matrix, the reverse pair gradient and the minimum
image of each periodic axis are compiled in only where used. Backward passes are off unless
``differentiable=True``.

Every neighbour loop is gather-style (particle i sums over its candidates, writes only its own
outputs, no atomics) and runs in cell order: through ``wp.hash_grid_point_id`` over a set in any order, or
straight through the thread index (``ordered=True``) over a set that :class:`~warp_sph.neighbours.CellOrder`
keeps physically sorted by cell, so that consecutive threads read neighbouring memory.
"""

import functools
import threading

import warp as wp

from .config import warp_dtype
from .kernels import kernel_functions
from .registry import operator_info


def _types(dtype: str):
    T = warp_dtype(dtype)
    return T, wp.types.vector(3, T), wp.types.matrix((3, 3), T)


@functools.cache
def neighbour_context(dtype: str):
    """The struct every neighbour loop receives: grid, cell scaling, box lengths, search radius."""
    T, vec, _ = _types(dtype)

    @wp.struct
    class NeighbourContext:
        grid: wp.uint64
        inv_cell: vec  # grid coordinates = cw_mul(x, inv_cell), unit cells
        query_radius: T  # search radius in grid coordinates
        box_len: vec  # periodic box lengths (used on periodic axes only)
        support: T  # R: pairs with r < R max(h_i, h_j) interact
        offset: int  # first thread index of this launch (CPU launches split over threads)

    return NeighbourContext


@functools.cache
def particle_index_func(dtype: str, ordered: bool):
    """(ctx, thread) -> particle: the thread's particle in cell order. ordered: the arrays are sorted by cell
    (CellOrder), thread t owns slot t + offset; else the grid's cell-sorted point ids give the order."""
    ctx_t = neighbour_context(dtype)

    @wp.func
    def particle_index(ctx: ctx_t, t: int):
        if wp.static(ordered):
            return t + ctx.offset
        return wp.hash_grid_point_id(ctx.grid, t + ctx.offset)

    return particle_index


@functools.cache
def separation_func(dtype: str, periodic: tuple):
    """x_i - x_j with the minimum image on the periodic axes only (wp.static per axis)."""
    T, vec, _ = _types(dtype)
    p = tuple(periodic) + (False,) * (3 - len(periodic))

    @wp.func
    def separation(xi: vec, xj: vec, box_len: vec):
        d = xi - xj
        if wp.static(p[0]):
            d[0] = d[0] - box_len[0] * wp.round(d[0] / box_len[0])
        if wp.static(p[1]):
            d[1] = d[1] - box_len[1] * wp.round(d[1] / box_len[1])
        if wp.static(p[2]):
            d[2] = d[2] - box_len[2] * wp.round(d[2] / box_len[2])
        return d

    return separation


@functools.cache
def neighbour_test_func(dtype: str, periodic: tuple):
    """(ctx, i, j, x_i, h_i, x_j, h_j) -> (inside, x_ij, r^2): j != i and r_ij < R max(h_i, h_j), minimum image
    on the periodic axes. The one candidate filter of every neighbour loop."""
    T, vec, _ = _types(dtype)
    ctx_t = neighbour_context(dtype)
    separation = separation_func(dtype, periodic)

    @wp.func
    def neighbour_test(ctx: ctx_t, i: int, j: int, xi: vec, hi: T, xj: vec, hj: T):
        xij = separation(xi, xj, ctx.box_len)
        r2 = wp.dot(xij, xij)
        rc = ctx.support * wp.max(hi, hj)
        return j != i and r2 < rc * rc, xij, r2

    return neighbour_test


@functools.cache
def pair_gradient_func(kernel: str, dim: int, dtype: str, form: str, with_grad_h: bool, reverse: bool):
    """(x_ij, r, h_i, h_j, grad h_i, grad h_j) -> (g_ij, g_ji): the per-pair kernel gradients.

    form "mean_h": g_ij = dW/dr(r, h_ij) x_ij / r with h_ij = (h_i + h_j)/2, and g_ji = -g_ij.
    form "own_h":  g_ij = xi^s_ij = dW/dr(r, h_i) e_ij [+ dW/dh(r, h_i) grad h_i]; g_ji = xi^s_ji
                   (computed only if `reverse`)."""
    T, vec, _ = _types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    half = T(0.5)

    if form == "mean_h":

        @wp.func
        def pair_gradients(xij: vec, r: T, hi: T, hj: T, ghi: vec, ghj: vec):
            g = kf.dWdr_r(r, half * (hi + hj)) * xij
            return g, -g

        return pair_gradients

    @wp.func
    def strong_gradient(xij: vec, r: T, h: T, gh: vec):
        # xi^s for the pair seen from the particle that owns (h, grad h); xij points away from it
        g = kf.dWdr_r(r, h) * xij
        if wp.static(with_grad_h):
            g = g + kf.dWdh(r, h) * gh
        return g

    @wp.func
    def pair_gradients(xij: vec, r: T, hi: T, hj: T, ghi: vec, ghj: vec):
        gi = strong_gradient(xij, r, hi, ghi)
        gj = vec()
        if wp.static(reverse):
            gj = strong_gradient(-xij, r, hj, ghj)
        return gi, gj

    return pair_gradients


@functools.cache
def particle_inputs_func(dtype: str, with_grad_h: bool, needs_B: bool):
    """(grad_h, B, k) -> (grad h_k, B_k): what a pair term needs of particle k besides its field values; the
    zero vector and the identity where the variant does not use them (nothing is read then)."""
    T, vec, mat = _types(dtype)

    @wp.func
    def particle_inputs(grad_h: wp.array(dtype=vec), B: wp.array(dtype=mat), k: int):
        gh = vec()
        Bk = wp.identity(n=3, dtype=T)
        if wp.static(with_grad_h):
            gh = grad_h[k]
        if wp.static(needs_B):
            Bk = B[k]
        return gh, Bk

    return particle_inputs


def _loop_parts(kernel, dim, dtype, periodic, form, with_grad_h, reverse):
    return (neighbour_context(dtype), neighbour_test_func(dtype, periodic),
            pair_gradient_func(kernel, dim, dtype, form, with_grad_h, reverse))


@functools.cache
def gradient_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, components: int = 1,
                    with_grad_h: bool = True, differentiable: bool = False, ordered: bool = False):
    """The gather kernel of one operator: out[i, c] = sum_j w_j pair(f[i,c], f[j,c], g_ij, g_ji, B_i, B_j).

    Arrays: x (vec3), w, h, grad_h (vec3; read only if the ∇h term is compiled), B (mat33; read only if
    the operator needs the correction matrix), f (N, components), out (N, components) of vec3."""
    spec = operator_info(operator)
    T, vec, mat = _types(dtype)
    grad_h_term = bool(spec.needs_grad_h and with_grad_h)
    ctx_t, neighbour_test, pair_gradients = _loop_parts(kernel, dim, dtype, periodic, spec.pair_gradient,
                                                        grad_h_term, spec.needs_reverse)
    pair = spec.pair
    inputs = particle_inputs_func(dtype, grad_h_term, spec.needs_correction)
    K = int(components)
    acc_t = wp.types.matrix((K, 3), T)
    index = particle_index_func(dtype, ordered)

    @wp.kernel(enable_backward=differentiable, module="unique")
    def gradient(ctx: ctx_t, x: wp.array(dtype=vec), w: wp.array(dtype=T), h: wp.array(dtype=T),
                 grad_h: wp.array(dtype=vec), B: wp.array(dtype=mat), f: wp.array2d(dtype=T),
                 out: wp.array2d(dtype=vec)):
        i = index(ctx, wp.tid())
        xi = x[i]
        hi = h[i]
        ghi, Bi = inputs(grad_h, B, i)
        acc = acc_t()
        for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
            hj = h[j]
            inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], hj)
            if inside:
                ghj, Bj = inputs(grad_h, B, j)
                gi, gj = pair_gradients(xij, wp.sqrt(r2), hi, hj, ghi, ghj)
                wj = w[j]
                for c in range(wp.static(K)):
                    acc[c] = acc[c] + wj * pair(f[i, c], f[j, c], gi, gj, Bi, Bj)
        for c in range(wp.static(K)):
            out[i, c] = acc[c]

    return gradient


@functools.cache
def correction_kernel(kernel: str, dim: int, periodic: tuple, dtype: str, form: str = "mean_h",
                      with_grad_h: bool = False, ordered: bool = False):
    """B_i = [sum_j w_j g_ij (x) (x_j - x_i)]^-1 (gradient as the first factor), with the identity as the
    fallback where |det M| <= det_min or the Frobenius condition number exceeds cond_max; flag[i] = 1
    marks a fallback. Unused axes (d < 3) get M_aa = 1."""
    T, vec, mat = _types(dtype)
    ctx_t, neighbour_test, pair_gradients = _loop_parts(kernel, dim, dtype, periodic, form, with_grad_h, False)
    inputs = particle_inputs_func(dtype, with_grad_h, False)  # B is this kernel's output: never read
    index = particle_index_func(dtype, ordered)

    @wp.kernel(enable_backward=False, module="unique")
    def correction(ctx: ctx_t, x: wp.array(dtype=vec), w: wp.array(dtype=T), h: wp.array(dtype=T),
                   grad_h: wp.array(dtype=vec), det_min: T, cond_max: T, B: wp.array(dtype=mat),
                   flag: wp.array(dtype=wp.int32)):
        i = index(ctx, wp.tid())
        xi = x[i]
        hi = h[i]
        ghi, Bi = inputs(grad_h, B, i)
        M = mat()
        for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
            hj = h[j]
            inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], hj)
            if inside:
                ghj, Bj = inputs(grad_h, B, j)
                gi, gj = pair_gradients(xij, wp.sqrt(r2), hi, hj, ghi, ghj)
                M = M + w[j] * wp.outer(gi, -xij)
        if wp.static(dim < 3):
            M[2, 2] = T(1.0)
        if wp.static(dim < 2):
            M[1, 1] = T(1.0)
        det = wp.determinant(M)
        ok = int(0)
        Binv = wp.identity(n=3, dtype=T)
        if wp.abs(det) > det_min:
            Minv = wp.inverse(M)
            cond = wp.sqrt(wp.ddot(M, M) * wp.ddot(Minv, Minv))
            if cond < cond_max:
                Binv = Minv
                ok = 1
        B[i] = Binv
        flag[i] = 1 - ok

    return correction


@functools.cache
def pair_list_kernel(dim: int, periodic: tuple, dtype: str, fill: bool):
    """fill=False: count[i] = number of interacting j; fill=True: their indices into
    pairs[offset[i] : offset[i] + count[i]] (candidate order)."""
    T, vec, _ = _types(dtype)
    ctx_t = neighbour_context(dtype)
    neighbour_test = neighbour_test_func(dtype, periodic)

    @wp.kernel(enable_backward=False, module="unique")
    def pair_list(ctx: ctx_t, x: wp.array(dtype=vec), h: wp.array(dtype=T), offset: wp.array(dtype=wp.int32),
                  out: wp.array(dtype=wp.int32)):
        i = wp.hash_grid_point_id(ctx.grid, wp.tid() + ctx.offset)
        xi = x[i]
        hi = h[i]
        k = int(0)
        if wp.static(fill):
            k = offset[i]
        for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
            inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], h[j])
            if inside:
                if wp.static(fill):
                    out[k] = j
                k += 1
        if wp.static(not fill):
            out[i] = k

    return pair_list


@functools.cache
def scale_points_kernel(dtype: str):
    """Grid coordinates of the points: cw_mul(x, inv_cell) (the grid has unit cells)."""
    T, vec, _ = _types(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def scale_points(x: wp.array(dtype=vec), inv_cell: vec, xs: wp.array(dtype=vec)):
        i = wp.tid()
        xs[i] = wp.cw_mul(x[i], inv_cell)

    return scale_points


@functools.cache
def cell_key_kernel(dtype: str):
    """key[i] = group << 30 | the linear index of i's grid cell (as the HashGrid numbers cells: x fastest, then y,
    then z, wrapped modulo the grid dimensions), group = 0 for i < split and 1 after; value[i] = i."""
    T, vec, _ = _types(dtype)

    @wp.func
    def wrap(c: int, n: int):
        k = c % n
        if k < 0:
            k += n
        return k

    @wp.kernel(enable_backward=False, module="unique")
    def cell_key(x: wp.array(dtype=vec), inv_cell: vec, dims: wp.vec3i, split: int, keys: wp.array(dtype=wp.int32),
                 values: wp.array(dtype=wp.int32)):
        i = wp.tid()
        s = wp.cw_mul(x[i], inv_cell)
        cx = wrap(int(wp.floor(s[0])), dims[0])
        cy = wrap(int(wp.floor(s[1])), dims[1])
        cz = wrap(int(wp.floor(s[2])), dims[2])
        key = (cz * dims[1] + cy) * dims[0] + cx
        if i >= split:
            key += 1 << 30
        keys[i] = key
        values[i] = i

    return cell_key


@functools.cache
def permute_kernel(dtype: str, kind: str):
    """dst[k] = src[perm[k]] for one element kind: "scalar" (dtype), "vec" (vec3), "mat" (mat33), "int" (int32)."""
    T, vec, mat = _types(dtype)
    E = {"scalar": T, "vec": vec, "mat": mat, "int": wp.int32}[kind]

    @wp.kernel(enable_backward=False, module="unique")
    def permute(src: wp.array(dtype=E), perm: wp.array(dtype=wp.int32), dst: wp.array(dtype=E)):
        k = wp.tid()
        dst[k] = src[perm[k]]

    return permute


def generated_source(kernel, device: str = "cpu") -> str:
    """The C++ that Warp generated for a factory kernel on the CPU (loads the module if needed)."""
    import glob
    import os

    module = kernel.module
    wp.load_module(module, device=device)
    for block_dim in (1, None, 256):
        ident = module.get_module_identifier(block_dim)
        path = os.path.join(wp.config.kernel_cache_dir, ident, ident + ".cpp")
        if os.path.exists(path):
            break
    else:
        found = sorted(glob.glob(os.path.join(wp.config.kernel_cache_dir, f"wp_{module.name}_*", "*.cpp")),
                       key=os.path.getmtime)
        if not found:
            raise FileNotFoundError(f"no generated source for module {module.name} in {wp.config.kernel_cache_dir}")
        path = found[-1]
    with open(path, encoding="utf-8") as fh:
        return fh.read()


# ------------------------------------------------------------------------------------------ CPU threads

_POOL = None
_LOADED: set = set()
_REC = threading.local()  # the StepPlan this thread is recording, if any


def cpu_threads() -> int:
    """Threads for gather launches on the CPU: $WARP_SPH_THREADS, else the number of cores."""
    import os

    try:
        return max(1, int(os.environ.get("WARP_SPH_THREADS", "") or (os.cpu_count() or 1)))
    except ValueError:
        return 1


#: below this many particles a launch is not worth splitting (a hand-off to a pool thread costs ~20-50 us)
SPLIT_MIN = 1024


def _pool(nthreads: int):
    global _POOL
    if _POOL is None or _POOL._max_workers != nthreads - 1:
        import concurrent.futures

        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, nthreads - 1), thread_name_prefix="warp_sph")
    return _POOL


def run_split(cmds: list) -> None:
    """Run pre-packed launches (``wp.Launch``) of disjoint index ranges at once: the calling thread runs the
    first, pool threads the others (the GIL is released while a CPU kernel runs)."""
    if len(cmds) == 1:
        cmds[0].launch()
        return
    pool = _pool(len(cmds))
    futures = [pool.submit(c.launch) for c in cmds[1:]]
    cmds[0].launch()
    for fu in futures:
        fu.result()


def launch_gather(kernel, dim: int, inputs: list, device: str) -> None:
    """Launch a gather kernel whose first input is a NeighbourContext. On the CPU, where Warp runs a launch on
    one thread, the index range is split into contiguous pieces run on several threads. Safe because gather
    kernels write only their own particles' outputs; results are bit-identical to one launch. While a
    :class:`StepPlan` records, the pieces are packed once and replayed by the plan. On CUDA: one launch."""
    nthreads = cpu_threads() if str(device).startswith("cpu") else 1
    if nthreads <= 1 or dim < SPLIT_MIN:
        wp.launch(kernel, dim=dim, inputs=inputs, device=device)  # captured, if a plan or graph records
        return
    key = (id(kernel), str(device))
    if key not in _LOADED:  # compile / load once, in this thread, before the worker threads use it
        wp.load_module(kernel.module, device=device)
        _LOADED.add(key)
    ctx = inputs[0]
    bounds = [dim * k // nthreads for k in range(nthreads + 1)]
    cmds = []
    for k in range(nthreads):
        lo, hi = bounds[k], bounds[k + 1]
        if hi <= lo:
            continue
        c = type(ctx)()
        c.grid, c.inv_cell, c.query_radius, c.box_len, c.support = (ctx.grid, ctx.inv_cell, ctx.query_radius,
                                                                    ctx.box_len, ctx.support)
        c.offset = ctx.offset + lo
        cmds.append(wp.launch(kernel, dim=hi - lo, inputs=[c] + list(inputs[1:]), device=device, record_cmd=True))
    plan = getattr(_REC, "plan", None)
    if plan is not None:
        plan.add_gather(cmds)
    else:
        run_split(cmds)


class StepPlan:
    """Device work recorded once and replayed: on the CPU, each run of ordinary launches becomes a captured
    graph and each split gather its pre-packed per-thread launches, so that threads and graph replay combine
    (Warp's CPU graphs run on one thread). On CUDA the whole recording is one CUDA graph.

    The recorded function must launch only kernels (no host reads) and take whatever changes between replays
    from device arrays; values baked into the launches are the recorder's to key on."""

    def __init__(self, device: str):
        self.device = str(device)
        self.cpu = self.device.startswith("cpu")
        self.items: list = []

    def record(self, fn) -> "StepPlan":
        if not self.cpu:
            with wp.ScopedCapture(device=self.device) as cap:
                fn()
            self.items = [("graph", cap.graph)]
            return self
        _REC.plan = self
        wp.capture_begin(device=self.device)
        try:
            fn()
        finally:
            graph = wp.capture_end(device=self.device)
            _REC.plan = None
        self.items.append(("graph", graph))
        return self

    def add_gather(self, cmds: list) -> None:
        self.items.append(("graph", wp.capture_end(device=self.device)))
        self.items.append(("split", cmds))
        wp.capture_begin(device=self.device)

    def replay(self) -> None:
        for kind, item in self.items:
            if kind == "graph":
                wp.capture_launch(item)
            else:
                run_split(item)
