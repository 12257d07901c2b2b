#!/bin/bash
# Issue 18's GPU runs of 2026-12-24 (fourth session), on a machine where bench/gpu_session.sh installed warp-sph:
#   bash bench/studies/gpu_issue18.sh profile DX...      SPHERIC 2 (classic / conservative, wall AV normal) with the profile
#                                                gauges, each run's CSV under $OUT/s2/
#   bash bench/studies/gpu_issue18.sh variant TAG DX KEY=VALUE...   one SPHERIC 2 run with extra --set options
#   bash bench/studies/gpu_issue18.sh flux_ab STEPS      sph_ale taylor_green_3d 64^3, STEPS steps, the cheaper flux
#                                                against the one before 594bdeb (bench/_ab_old first on PYTHONPATH),
#                                                alternating twice
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT/s2"
S2="python docs/spheric2.py run --device cuda --slot divergence=classic --slot pressure_gradient=conservative \
--set wall_artificial_viscosity=normal --out-dir $OUT/s2"
case $1 in
  profile) shift; $S2 --tag cc --dx "$@" ;;
  variant) TAG=$2; DX=$3; shift 3; SETS=(); for kv in "$@"; do SETS+=(--set "$kv"); done
           $S2 --tag "cc-$TAG" --dx "$DX" "${SETS[@]}" ;;
  flux_ab) for k in 1 2; do for which in new old; do
             if [ $which = old ]; then PP=bench/_ab_old:$PYTHONPATH; else PP=$PYTHONPATH; fi
             PYTHONPATH=$PP python - "$2" "$which" <<'PY'
import sys, json, math, warp_sph, warp_sph_schemes
r = warp_sph.simulate("taylor_green_3d", scheme="sph_ale", dx=2 * math.pi / 64, t_end=10.0, max_steps=int(sys.argv[1]),
                      diag_every=50, device="cuda")
print(json.dumps({"flux": sys.argv[2], "schemes": warp_sph_schemes.__file__, "steps": r.steps, "status": r.status,
                  "run_time_s": round(r.run_time_s, 3), "ms_per_step": round(1e3 * r.run_time_s / r.steps, 3),
                  "ns_per_particle_step": round(1e9 * r.run_time_s / r.steps / r.particles, 2),
                  "E_end": r.diagnostics["kinetic_energy"][-1]}), flush=True)
PY
           done; done ;;
esac
