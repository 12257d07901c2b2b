"""Launching: gather launches split over CPU threads, step plans recorded once and replayed, compile timing.

Warp runs a CPU launch on one thread. A gather kernel writes only its own particles' outputs, so its index range
can be cut into contiguous pieces run at once on several threads (the GIL is released while a CPU kernel runs):
results are bit-identical to one launch. A :class:`StepPlan` records a chunk of steps once and replays it: on the
CPU, each run of ordinary launches becomes a captured graph and each split gather its pre-packed per-thread
launches, so threads and graph replay combine (each split site measuring whether splitting pays:
:class:`TunedSplit`), and :func:`when` a sub-plan run only where a device flag is set; on CUDA the whole
recording is one CUDA graph.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import time

import warp as wp

_LOADED: set = set()


_WORKERS: list = []  # the pool threads of run_split (started on first use, kept for the process)


_SPLIT_LOCK = threading.Lock()  # one split at a time uses the pool; another thread meanwhile runs its own serially


_REC = threading.local()  # the StepPlan this thread is recording, if any


#: below this many particles a launch is not worth splitting (a hand-off to a pool thread costs ~20 us)
SPLIT_MIN = 1024


def cpu_threads() -> int:
    """Threads for gather launches on the CPU: $WARP_SPH_THREADS, else the number of cores."""
    try:
        return max(1, int(os.environ.get("WARP_SPH_THREADS", "") or (os.cpu_count() or 1)))
    except ValueError:
        return 1


class _Worker:
    """A pool thread that runs one pre-packed launch per hand-off. Two plain locks are the hand-off (go: the
    caller releases it with the launch in the slot; done: the worker releases it when the launch returned): ~20 us
    per split on this machine against ~40-70 us through a ThreadPoolExecutor's queue and futures. It waits on a
    lock, it does not spin (a spinning pool is what collapses when the cores are shared)."""

    def __init__(self):
        self.go, self.done = threading.Lock(), threading.Lock()
        self.go.acquire()
        self.done.acquire()
        self.cmd, self.error = None, None
        threading.Thread(target=self._loop, daemon=True, name=f"warp_sph-{len(_WORKERS) + 1}").start()

    def _loop(self) -> None:
        while True:
            self.go.acquire()
            try:
                self.cmd.launch()
            except BaseException as exc:  # handed to the caller, which raises it
                self.error = exc
            self.done.release()


def _forget_workers_in_child() -> None:
    # a forked child has none of the parent's threads: its copies of the workers would never answer
    global _SPLIT_LOCK
    _WORKERS.clear()
    _SPLIT_LOCK = threading.Lock()

os.register_at_fork(after_in_child=_forget_workers_in_child)


def run_split(cmds: list) -> None:
    """Run pre-packed launches (``wp.Launch``) of disjoint index ranges at once: the calling thread runs the
    first, pool threads the others (serially on the calling thread while another thread's split holds the pool)."""
    if len(cmds) == 1 or not _SPLIT_LOCK.acquire(blocking=False):
        _serial(cmds)
        return
    try:
        while len(_WORKERS) < len(cmds) - 1:
            _WORKERS.append(_Worker())
        workers = _WORKERS[: len(cmds) - 1]
        for w, c in zip(workers, cmds[1:]):
            w.cmd = c
            w.go.release()
        try:
            cmds[0].launch()
        finally:  # (the pool threads' pieces end before anything else is handed to them)
            for w in workers:
                w.done.acquire()
        errors = [w.error for w in workers if w.error is not None]
        for w in workers:
            w.cmd, w.error = None, None
        if errors:
            raise errors[0]
    finally:
        _SPLIT_LOCK.release()


class TunedSplit:
    """Whether a split launch of a recorded plan pays, measured: a hand-off to a pool thread costs 20-60 us (more
    when its core has been idle), and a pass of little work per row (the wall pass over mostly empty rows, a
    refill whose work sits in one half of the range) can run slower split than on one thread. One per launch
    site of a plan (the same kernel over the same range, whichever step of the chunk): for TRIALS runs each it
    alternates split and serial (the same pieces one after the other on the calling thread: the same bits),
    then keeps the faster by the median; it measures again every RETUNE runs (the work per row changes as a flow
    evolves, and so does the machine's load)."""

    TRIALS = 9
    RETUNE = 1000

    def __init__(self):
        self.split = True
        self.runs = 0
        self.times = ([], [])  # (serial, split) seconds of this round's trials

    def run(self, cmds: list) -> None:
        k = self.runs % self.RETUNE
        self.runs += 1
        if k >= 2 * self.TRIALS:
            _run(cmds, self.split)
            return
        split = bool(k % 2)
        t = time.perf_counter()
        _run(cmds, split)
        self.times[split].append(time.perf_counter() - t)
        if k == 2 * self.TRIALS - 1:
            serial, threaded = (sorted(ts)[len(ts) // 2] for ts in self.times)
            self.split = threaded < serial
            self.times = ([], [])


def _serial(cmds: list) -> None:
    """The pieces one after the other on the calling thread (the same bits as split)."""
    for c in cmds:
        c.launch()


def _run(cmds: list, split: bool) -> None:
    (run_split if split else _serial)(cmds)


def when(flag, fn) -> None:
    """Run ``fn`` (launches only) where the int32 device flag ``flag[0]`` is set, skipped where it is 0. ``fn``
    must be right whatever the flag says (its kernels gate themselves): the skip is for speed only. On the CPU,
    while a :class:`StepPlan` records, ``fn`` becomes a sub-plan that the replay runs after reading the flag (a
    memory read: launches there are synchronous), and eagerly the flag is read at once. On CUDA ``fn`` runs every
    time, unless WARP_SPH_CUDA_CONDITIONAL=1: then, inside a graph capture (the run loop's chunks), ``fn`` becomes
    the body of a conditional graph node (wp.capture_if; CUDA 12.4+ in Warp's build and the driver) that the device
    runs only while the flag is up (eager launches still run it every time: reading the flag would synchronise
    with the host). Off by default until measured on a GPU (bench/studies/cuda_conditional.py is the A/B, bit-identical
    end fields expected; bench/PROFILING.md)."""
    if not flag.device.is_cpu:
        if _conditional_nodes() and flag.device.is_capturing:
            wp.capture_if(flag, on_true=fn)
        else:
            fn()
        return
    plan = getattr(_REC, "plan", None)
    if plan is None:
        if _flag_set(flag):
            fn()
        return
    plan.add_when(flag, fn)


def _conditional_nodes() -> bool:
    return os.environ.get("WARP_SPH_CUDA_CONDITIONAL", "0") == "1" and wp.is_conditional_graph_supported()


def _flag_set(flag) -> bool:
    return ctypes.c_int32.from_address(flag.ptr).value != 0


class _Pieces:
    """Several pre-packed launches one thread runs one after the other (an interleaved split's share)."""

    def __init__(self, cmds: list):
        self.cmds = cmds
        self.kernel = cmds[0].kernel

    def launch(self) -> None:
        _serial(self.cmds)


def launch_gather(kernel, dim: int, inputs: list, device: str, shift, interleave: int = 1) -> None:
    """Launch a gather kernel over `dim` threads whose first input locates its threads: ``shift(inputs[0], lo)``
    is that input for the piece of threads that starts at thread lo (for a neighbour pass, its context with the
    offset moved by lo: :func:`warp_sph.neighbours.grid.shifted_context`). On the CPU the range is split into
    contiguous pieces run on several threads (``interleave`` > 1: nthreads x interleave pieces dealt round-robin,
    for a pass whose work is concentrated in part of its range); while a :class:`StepPlan` records, the pieces are
    packed once and replayed by the plan. On CUDA: one launch."""
    nthreads = cpu_threads() if str(device).startswith("cpu") else 1
    if nthreads <= 1 or dim < SPLIT_MIN:
        wp.launch(kernel, dim=dim, inputs=inputs, device=device)  # captured, if a plan or graph records
        return
    key = (id(kernel), str(device))
    if key not in _LOADED:  # compile / load once, in this thread, before the worker threads use it
        wp.load_module(kernel.module, device=device)
        _LOADED.add(key)
    ctx = inputs[0]
    npieces = nthreads * max(1, int(interleave))
    bounds = [dim * k // npieces for k in range(npieces + 1)]
    pieces = [wp.launch(kernel, dim=hi - lo, inputs=[shift(ctx, lo)] + list(inputs[1:]),
                        device=device, record_cmd=True) if hi > lo else None
              for lo, hi in zip(bounds[:-1], bounds[1:])]
    cmds = [p for p in pieces if p is not None] if npieces == nthreads else \
        [_Pieces(share) for share in ([p for p in pieces[t::nthreads] if p is not None] for t in range(nthreads))
         if share]
    plan = getattr(_REC, "plan", None)
    if plan is not None:
        plan.add_gather(cmds, (id(kernel), dim, npieces))
    else:
        run_split(cmds)


class StepPlan:
    """Device work recorded once and replayed: on the CPU, each run of ordinary launches becomes a captured
    graph and each split gather its pre-packed per-thread launches (Warp's CPU graphs run on one thread). On
    CUDA the whole recording is one CUDA graph.

    The recorded function must launch only kernels (no host reads) and take whatever changes between replays
    from device arrays; values baked into the launches are the recorder's to key on."""

    def __init__(self, device: str):
        self.device = str(device)
        self.cpu = self.device.startswith("cpu")
        self.items: list = []
        self.tuners: dict = {}  # launch site -> TunedSplit (shared by the steps of the chunk, and by sub-plans)

    def record(self, fn) -> "StepPlan":
        if not self.cpu:
            with wp.ScopedCapture(device=self.device) as cap:
                fn()
            self.items = [("graph", cap.graph)]
            return self
        outer = getattr(_REC, "plan", None)  # a sub-plan (add_when) records inside its plan's recording
        _REC.plan = self
        wp.capture_begin(device=self.device)
        try:
            fn()
        finally:
            graph = wp.capture_end(device=self.device)
            _REC.plan = outer
        self.items.append(("graph", graph))
        return self

    def add_gather(self, cmds: list, site) -> None:
        """A split launch (its pieces) at a launch site (a key: the steps of a chunk share the site's tuner)."""
        self.items.append(("graph", wp.capture_end(device=self.device)))
        self.items.append(("split", (self.tuners.setdefault(site, TunedSplit()), cmds)))
        wp.capture_begin(device=self.device)

    def add_when(self, flag, fn) -> None:
        self.items.append(("graph", wp.capture_end(device=self.device)))
        sub = StepPlan(self.device)
        sub.tuners = self.tuners
        self.items.append(("when", (flag, sub.record(fn))))
        wp.capture_begin(device=self.device)

    def replay(self) -> None:
        for kind, item in self.items:
            if kind == "graph":
                wp.capture_launch(item)
            elif kind == "split":
                item[0].run(item[1])
            elif _flag_set(item[0]):
                item[1].replay()


def load_kernels(kernels, device: str, grid=None) -> float:
    """Compile (or load from the cache) the modules of the given kernels on a device; returns the seconds it took.
    None entries are skipped; gather kernels as the variant a pass over `grid` runs (its neighbour search, its
    list: GatherKernel.for_grid), the default variant without a grid."""
    t0 = time.perf_counter()
    for k in kernels:
        if k is not None:
            variants = k.for_grid(grid) if grid is not None and hasattr(k, "for_grid") else k
            for v in variants if isinstance(variants, list) else [variants]:
                wp.load_module(v.module, device=device)
    return time.perf_counter() - t0


def generated_source(kernel, device: str = "cpu") -> str:
    """The C++ that Warp generated for a kernel (a wp.Kernel or anything with a ``.module``) on the CPU; loads the
    module if needed. For tests that check what a variant compiles in."""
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
