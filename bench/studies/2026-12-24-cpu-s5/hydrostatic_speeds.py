import numpy as np, warp_sph
for case in ("hydrostatic", "hydrostatic_3d"):
    r = warp_sph.simulate(case, dx=0.05, device="cpu")
    x, u = r.fields["x"], r.fields["velocity"]; s = np.linalg.norm(u, axis=1)
    col = np.round(x[:, 0] / 0.05 - 0.5).astype(int)
    print(case, "mean speed per x column (first 4, middle, last 2):", [f"{s[col == c].mean():.1e}" for c in (0, 1, 2, 3, 20, 38, 39)])
    row = np.round(x[:, 1] / 0.05 - 0.5).astype(int)
    print("   per y row near bottom/top:", [f"{s[row == c].mean():.1e}" for c in (0, 1, 2, 8, 15, 16, 17)])
