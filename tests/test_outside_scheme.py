"""A third party's scheme (tests/outside_scheme.py: public names only) installed through the entry-point groups
warp_sph.schemes and warp_sph.cases of a distribution on sys.path, then run like a built-in one."""

import importlib
import sys

import numpy as np

import warp_sph
from warp_sph.run.specs import CASES, SCHEMES


def test_an_outside_scheme_installs_through_entry_points_and_runs(tmp_path):
    assert "heat" not in warp_sph.scheme_names()  # the registries are read before the package is installed
    dist = tmp_path / "outside_heat-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: outside-heat\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[warp_sph.schemes]\nheat = outside_scheme:SCHEME\n\n"
                                           "[warp_sph.cases]\nheat = outside_scheme:CASES\n")
    sys.path.insert(0, str(tmp_path))
    importlib.invalidate_caches()
    try:
        SCHEMES.refresh()
        CASES.refresh()
        assert "heat" in warp_sph.scheme_names() and "heat_decay" in warp_sph.case_names()
        assert SCHEMES.source("heat") == "entry point outside_scheme:SCHEME"
        r = warp_sph.simulate("heat_decay", t_end=2.0)
        assert r.status == "ok" and r.summary["integrator"] == "euler" and r.steps > 10
        # the Brookshaw Laplacian of a lattice at h = 1.3 dx: the decay rate of exp(-8 pi^2 kappa t) to a few percent
        assert r.errors["decay_rate_error"] < 0.06, r.errors
        assert r.measures["decay_rate"] < 0
        # a blow-up of the outside scheme is reported with its own field
        bad = warp_sph.simulate("heat_decay", cfl=40.0, t_end=2000.0, diag_every=50)
        assert bad.status == "failed" and bad.failure["field"] == "temperature"
        assert np.all(np.isfinite(bad.fields["temperature"]))
    finally:
        sys.path.remove(str(tmp_path))
        warp_sph.unregister_case("heat_decay")
        warp_sph.unregister_scheme("heat")
