"""verify() and the `warp-sph` command: every declared property holds, output as table and JSON,
exit codes that distinguish bad input (2) from a failed property (1)."""

import json

import numpy as np
import pytest

import warp_sph
from warp_sph import cli
from warp_sph.particles import SETS


@pytest.fixture(scope="module")
def report():
    return warp_sph.verify(levels=2)


def test_all_declared_properties_hold(report):
    assert report.ok, report.failures
    ops = {r.operator for r in report.rows}
    assert {"raw", "classic", "conservative", "renormalised", "renormalised_conservative", "lacome_strong",
            "lacome"} <= ops
    assert {(r.set, r.dim) for r in report.rows} == {(s, d) for s in SETS for d in (1, 2, 3)}
    for r in report.rows:
        assert np.isfinite([r.zero_order, r.linear_error, r.conservation]).all()
        # the observed orders in 3-D only with full=True (a second, larger 3-D set): NaN (n/a) without it
        assert np.isfinite(r.order) == (r.dim < 3)


def test_verify_reports_expected_behaviour(report):
    rows = {(r.operator, r.set, r.dim): r for r in report.rows}
    # renormalised converges at second order on the periodic lattice (smoothing error O(h^2))
    assert rows[("renormalised", "lattice", 2)].order > 1.7
    assert rows[("renormalised", "truncated", 2)].checks["exact_linear"] == "ok"
    assert rows[("classic", "jittered", 2)].checks["conservative"] == "violated"
    assert rows[("conservative", "jittered", 2)].checks["exact_constant"] == "violated"
    # raw is its own adjoint (h_ij symmetric): checked to round-off on every set, graded h included
    assert all(r.checks["adjoint"] == "ok" for (op, _, _), r in rows.items() if op == "raw")


def test_a_false_declaration_is_caught(monkeypatch):
    import dataclasses

    from warp_sph.ops import spec as registry

    lying = dataclasses.replace(registry.operator_info("classic"), conservative=True)
    monkeypatch.setitem(registry.OPERATORS._specs, "classic", lying)
    rep = warp_sph.verify("classic", sets=("jittered",), dims=(2,), levels=2)
    assert not rep.ok and "declared conservative does not hold" in rep.failures[0]
    assert cli.main(["verify", "classic", "--dims", "2", "--levels", "2"]) == 1


def test_cli_verify_json(capsys):
    assert cli.main(["verify", "renormalised", "--dims", "1", "2", "--levels", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["kernel"] == "wendland_c2" and len(out["rows"]) == 8


def test_cli_table_and_list(capsys):
    assert cli.main(["verify", "classic", "--dims", "1"]) == 0
    text = capsys.readouterr().out
    assert "all declared properties hold" in text and "classic" in text
    assert cli.main(["list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert {o["name"] for o in listed["operators"]} >= {"lacome", "renormalised"}
    assert {k["name"] for k in listed["kernels"]} == {"cubic", "quintic", "wendland_c2", "wendland_c4"}


def test_cli_bad_input_exit_code(capsys):
    assert cli.main(["verify", "clasic"]) == 2
    assert "Did you mean 'classic'" in capsys.readouterr().err
