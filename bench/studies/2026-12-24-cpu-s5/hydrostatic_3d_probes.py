import numpy as np, warp_sph, sys
variants = {"default": {}, "classic": {"operators": {"divergence": "classic", "pressure_gradient": "conservative"}},
            "wall_both": {"wall_pairs_uncorrected": "both", "wall_artificial_viscosity": "normal"},
            "wall_div": {"wall_pairs_uncorrected": "divergence"}, "h16": {"h_factor": 1.6}, "none": {"diffusion": "none"}}
for case, name in (a.split(":") for a in sys.argv[1:]):
    try:
        r = warp_sph.simulate(case, dx=0.05, device="cpu", **variants[name])
    except Exception as e:
        print(case, name, "ERR", e); continue
    s = np.linalg.norm(r.fields["velocity"], axis=1); x = r.fields["x"]
    col = np.round(x[:, 0] / 0.05 - 0.5).astype(int)
    print(case, name, {k: round(v, 5) for k, v in r.errors.items()}, "rms", f"{np.sqrt(np.mean(s**2)):.1e}",
          "cols", [f"{s[col == c].mean():.1e}" for c in (0, 1, 2, 3, 20)], flush=True)
