import json, numpy as np, warp_sph
from warp_sph_schemes.wcsph.cases_tank import outside_tank, tank_excursion
dx = 0.03
for extra in ({}, {"wall_pairs_uncorrected": "divergence"}):
    r = warp_sph.simulate("dam_break_3d", dx=dx, w=0.24, **extra)
    x = np.asarray(r.fields["x"]); size = 4.0
    out = outside_tank(x[:, :2], size)
    xo = x[out]
    print(json.dumps({"extra": extra, "status": r.status, "run_time_s": round(r.run_time_s, 1),
                      "penetrated": r.measures["penetrated"], "excursion_dx": tank_excursion(x[:, :2], size) / dx,
                      "past_first_row": int((np.minimum(x[:, 1], x[:, 0]) < -dx / 2).sum()),
                      "below_floor": int((x[:, 1] < 0).sum()), "below_3_rows": int((x[:, 1] < -3 * dx).sum()),
                      "x_range_out": [float(xo[:, 0].min()), float(xo[:, 0].max())] if len(xo) else None,
                      "y_min": float(x[:, 1].min()),
                      "fronts": [round(r.measures[f"front_T{k}"], 4) for k in (1, 2, 3)],
                      "front_edge_error": r.errors["front_edge_error"]}), flush=True)
