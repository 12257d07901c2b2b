"""The speed paths change how work is laid out, never what is computed: physical sorting by cell, gather
launches split over threads, recorded step plans (CPU graphs + threaded gathers). Each is checked against the
plain path: bit-identical where only the schedule changes, to round-off where the summation order changes."""

import numpy as np
import pytest
import warp as wp
from warp_sph.particles import make_set

import warp_sph
from warp_sph.base import launch
from warp_sph.neighbours.nlist import NeighbourGrid
from warp_sph.neighbours.order import CellOrder

from conftest import DEVICE


@wp.kernel(enable_backward=False)
def _add_one(a: wp.array(dtype=wp.int32)):
    a[0] = a[0] + 1


@pytest.fixture
def small_split(monkeypatch):
    monkeypatch.setattr(launch, "SPLIT_MIN", 64)  # exercise the threaded path on test-sized sets


def test_cell_order_sorts_by_group_then_cell_and_keeps_rows_together():
    import warp as wp

    p = make_set("jittered", 24, 2)
    rng = np.random.default_rng(3)
    perm = rng.permutation(p.n)
    x = np.zeros((p.n, 3))
    x[:, :2] = p.positions[perm]
    xw = wp.array(x, dtype=wp.vec3d, device=DEVICE)  # the suite's device (cpu, or cuda:0 on a GPU machine)
    tag = wp.array(np.arange(p.n, dtype=np.float64), dtype=wp.float64, device=DEVICE)
    grid = NeighbourGrid(xw, 2, 0.1, 2.0, p.box, p.periodic, "float64", DEVICE)
    split = p.n // 3
    cells = CellOrder(grid, {"x": (xw, "vec"), "tag": (tag, "scalar")}, split=split)
    cells.apply(xw)
    order = cells.order_numpy()
    assert sorted(order[:split]) == list(range(split))  # the first group stays in front
    assert np.array_equal(tag.numpy(), order.astype(np.float64))  # every array moved with the same permutation
    assert np.array_equal(xw.numpy(), x[order])
    c = np.floor(xw.numpy()[:, :2] / grid.cell[:2]).astype(int) % np.array(grid.dims[:2])
    key = c[:, 1] * grid.dims[0] + c[:, 0]
    assert np.all(np.diff(key[:split]) >= 0) and np.all(np.diff(key[split:]) >= 0)
    assert np.array_equal(cells.to_user(xw.numpy(), order), x)


@pytest.mark.parametrize("dim", [2, 3])
def test_sorted_evaluator_equals_unsorted_one(dim):
    # a shuffled set: sorting changes the summation order only (float64: round-off), and pairs not at all
    p = make_set("jittered", 20 if dim == 2 else 8, dim)
    perm = np.random.default_rng(1).permutation(p.n)
    q = warp_sph.Particles(p.positions[perm], p.volumes[perm], p.h[perm], box=p.box, periodic=p.periodic)
    f = np.sin(3 * q.positions[:, 0]) + q.positions[:, -1] ** 2
    a = warp_sph.Evaluator(q, reorder=True)
    b = warp_sph.Evaluator(q, reorder=False)
    assert a.reorder and not b.reorder
    for op in ("classic", "renormalised", "lacome"):
        ga, gb = a.gradient(f, op), b.gradient(f, op)
        assert np.max(np.abs(ga - gb)) <= 1e-12 * np.abs(gb).max(), op
    for u, v in zip(a.pairs(), b.pairs()):
        assert np.array_equal(u, v)
    assert np.array_equal(a.fallback_mask(), b.fallback_mask())


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("case,kw", [("stoker", {"dx": 0.06, "order": 2}),
                                     ("stoker", {"dx": 0.06, "order": 2, "lagrangian": True}),
                                     ("dam_break", {"dx": 0.1, "t_end": 0.1, "neighbour_skin": 0.0}),  # the grid
                                     # the neighbour list: refills (grid and fill) skipped by the plan's flag reads
                                     ("dam_break", {"dx": 0.1, "t_end": 0.2, "neighbour_skin": 0.2, "shifting": False,
                                                    "reorder_every": 20, "operators": {
                                                        "divergence": "classic",
                                                        "pressure_gradient": "conservative"}}),
                                     ("taylor_green", {"dx": 1 / 16, "t_end": 0.05, "integrator": "rk4"})])
def test_step_plan_is_bit_identical_to_eager_launches(monkeypatch, small_split, case, kw, threads):
    # chunks of steps recorded once and replayed (CPU graphs, threaded gathers in between) give the same bits as
    # launching every kernel from Python on one thread
    monkeypatch.setenv("WARP_SPH_THREADS", "1")
    monkeypatch.setenv("WARP_SPH_GRAPH", "0")
    eager = warp_sph.simulate(case, **kw)
    monkeypatch.setenv("WARP_SPH_THREADS", str(threads))
    monkeypatch.setenv("WARP_SPH_GRAPH", "1")
    plan = warp_sph.simulate(case, **kw)
    assert plan.summary["graph_capture"] and not eager.summary["graph_capture"]
    assert plan.steps == eager.steps and plan.time == eager.time
    for k in eager.fields:
        assert np.array_equal(plan.fields[k], eager.fields[k]), k


def test_when_skips_on_a_lowered_flag_eagerly_and_in_a_replayed_plan(cpu_compiler):
    flag = wp.zeros(1, dtype=wp.int32, device="cpu")
    out = wp.zeros(1, dtype=wp.int32, device="cpu")

    def bump():
        wp.launch(_add_one, dim=1, inputs=[out], device="cpu")

    launch.when(flag, bump)
    assert out.numpy()[0] == 0
    flag.fill_(1)
    launch.when(flag, bump)
    assert out.numpy()[0] == 1
    plan = launch.StepPlan("cpu").record(lambda: (wp.launch(_add_one, dim=1, inputs=[out], device="cpu"),
                                                  launch.when(flag, bump)))
    assert out.numpy()[0] == 1  # recording runs nothing
    plan.replay()
    assert out.numpy()[0] == 3
    flag.zero_()  # the flag is read at each replay, not when recording
    plan.replay()
    assert out.numpy()[0] == 4


def test_a_split_launch_raises_its_pool_threads_error():
    class Failing:
        def launch(self):
            raise RuntimeError("piece 2 failed")

    class Fine:
        ran = 0

        def launch(self):
            Fine.ran += 1

    with pytest.raises(RuntimeError, match="piece 2 failed"):
        launch.run_split([Fine(), Failing()])
    with pytest.raises(RuntimeError, match="piece 2 failed"):  # the calling thread's piece fails
        launch.run_split([Failing(), Fine()])
    launch.run_split([Fine(), Fine(), Fine()])  # the pool is usable after the errors
    assert Fine.ran == 5


class _Count:
    def __init__(self):
        self.runs = 0

    def launch(self):
        self.runs += 1


def _split_in_child(queue):
    cmds = [_Count(), _Count()]
    launch.run_split(cmds)
    queue.put([c.runs for c in cmds])


def test_a_forked_child_splits_with_its_own_pool_threads():
    # the parent's pool threads do not exist in a forked child: it starts its own (a child of a process that had
    # split a launch used to wait for them forever)
    import multiprocessing

    launch.run_split([_Count(), _Count()])  # the parent's pool is up
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_split_in_child, args=(queue,), daemon=True)
    child.start()
    child.join(timeout=60)
    if child.exitcode is None:
        child.kill()
    assert child.exitcode == 0 and queue.get(timeout=5) == [1, 1]


def test_a_plans_split_launch_keeps_what_measures_faster(monkeypatch):
    import threading
    import time

    class Piece:
        def __init__(self, pool_cost):
            self.pool_cost, self.runs = pool_cost, 0

        def launch(self):  # costs 2 ms, or pool_cost on a pool thread (a slow hand-off, a busy core)
            self.runs += 1
            time.sleep(self.pool_cost if threading.current_thread().name.startswith("warp_sph") else 0.002)

    monkeypatch.setattr(launch.TunedSplit, "TRIALS", 3)
    for pool_cost, want in ((0.002, True), (0.012, False)):  # split: 2 ms against 4 serial / 12 against 4
        tuner, cmds = launch.TunedSplit(), [Piece(pool_cost), Piece(pool_cost)]
        for _ in range(8):
            tuner.run(cmds)
        assert tuner.split is want and cmds[1].runs == 8


def test_sorting_wcsph_keeps_the_setup_order_and_the_physics():
    # 60 steps of the Taylor-Green vortex, sorted every chunk or never: fields come back in the set-up's
    # particle order and agree to round-off growth
    kw = dict(dx=1 / 16, max_steps=60, t_end=1.0, diag_every=20)
    never = warp_sph.simulate("taylor_green", reorder_every=0, **kw)
    often = warp_sph.simulate("taylor_green", reorder_every=20, **kw)
    assert never.summary["cell_sorts"] == 0 and often.summary["cell_sorts"] == 3
    # row by row: the unsorted run keeps the set-up order, so equality per row is the order check
    for k in ("x", "velocity", "density"):
        scale = np.abs(never.fields[k]).max()
        assert np.max(np.abs(often.fields[k] - never.fields[k])) <= 1e-9 * scale, k
