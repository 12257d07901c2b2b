#!/bin/bash
# One device-machine call (after an earlier call copied .gpu/warp-part-aa to /tmp/wp): assemble Warp, install
# warp-sph (registers the entry points), print the GPU, run the GPU targets, then the CUDA tests.
#   bash bench/gpu_session.sh [targets-seconds] [tests-seconds] [extra targets.py arguments...]
# A seconds value of 0 skips that part. Environment (all optional):
#   SUITE=all          the whole test suite (default: the GPU subset below)
#   PYTEST_ARGS="-n 8 --dist loadfile"   extra pytest arguments (pytest-xdist is in the device image)
#   TRIAL_S=seconds TRIAL_ARGS="--cell-divisions 2 ..."   a second targets.py run (targets_trial.txt / .json)
#                      (e.g. TRIAL_ARGS="--skin 0.15 --no-plain --no-3d --operators classic": the neighbour list)
#   SCALE_S=seconds SCALE_ARGS="..."                      bench/scale.py (scale.txt / .json / .png)
#   TGV_S=seconds      taylor_green_3d at 64^3, wcsph then sph_ale (tgv3d_gpu.txt and docs/tgv3d/*-64.csv)
#   ADJ_S=seconds      the differentiable paths on the GPU (adjoint_gpu.txt): bench/backward.py (operators, 2-D,
#                      256^2 particles) and bench/adjoint_run.py for taylor_green (wcsph) and bump_subcritical
# Everything is written under $OUT: gpu_session.txt (GPU, pip), targets_gpu.txt / .json, tests_cuda.txt and the
# optional files above (at most 8 files come back from a call).
set -u
OUT=${OUT:-/tmp/out}
TB=${1:-300}; TT=${2:-180}; shift 2 2>/dev/null || shift $#
mkdir -p "$OUT" /tmp/site /tmp/wp
LOG="$OUT/gpu_session.txt"
if [ ! -f /tmp/site/warp/__init__.py ]; then
  cp .gpu/warp-part-ab /tmp/wp/ && cat /tmp/wp/warp-part-* | xz -d | tar -x -C /tmp/site \
    || { echo "step failed: assembling warp from the two parts" | tee -a "$LOG"; exit 3; }
fi
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1
pip install -q --no-index --no-deps --no-build-isolation --target /tmp/site --upgrade . .whl/*.whl >>"$LOG" 2>&1 \
  || { echo "step failed: pip install"; tail -20 "$LOG"; exit 3; }
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv | tee -a "$LOG"
python -V 2>&1 | tee -a "$LOG"
if [ "$TB" -gt 0 ]; then
  timeout "$TB" python bench/targets.py gpu --json "$OUT/targets_gpu.json" "$@" 2>&1 | tee "$OUT/targets_gpu.txt"
fi
if [ "${TRIAL_S:-0}" -gt 0 ]; then
  echo "== trial: targets.py gpu ${TRIAL_ARGS:-}"
  # shellcheck disable=SC2086
  timeout "$TRIAL_S" python bench/targets.py gpu --json "$OUT/targets_trial.json" ${TRIAL_ARGS:-} 2>&1 \
    | tee "$OUT/targets_trial.txt"
fi
if [ "${SCALE_S:-0}" -gt 0 ]; then
  echo "== scale (at most $SCALE_S s)"
  # shellcheck disable=SC2086
  timeout "$SCALE_S" python bench/scale.py --budget-s $((SCALE_S * 8 / 10)) --json "$OUT/scale.json" \
    --png "$OUT/scale.png" ${SCALE_ARGS:-} 2>&1 | tee "$OUT/scale.txt"
fi
if [ "${ADJ_S:-0}" -gt 0 ]; then
  echo "== differentiable paths (at most $ADJ_S s)"
  (timeout $((ADJ_S / 3)) python bench/backward.py --device cuda --n 256 --repeat 3 \
     --operators classic,renormalised,lacome,lacome_consistent
   timeout $((ADJ_S / 3)) python bench/adjoint_run.py --device cuda --case taylor_green --dx 0.03125 0.015625 \
     --steps 100 --k 10 --repeat 2
   timeout $((ADJ_S / 3)) python bench/adjoint_run.py --device cuda --case bump_subcritical --dx 0.05 0.01 \
     --steps 100 --k 10 --repeat 2) 2>&1 | grep -v "^Module" | tee "$OUT/adjoint_gpu.txt"
fi
if [ "${TGV_S:-0}" -gt 0 ]; then
  # issue 18: taylor_green_3d at 64^3 on the GPU, both schemes (docs/cases-3d.md); the E(t) files come back in $OUT
  echo "== taylor_green_3d 64^3 (at most $TGV_S s)"
  (timeout $((TGV_S * 2 / 3)) python docs/taylor_green_3d.py run --n 64 --diag-every 20 --device cuda
   timeout $((TGV_S / 3)) python docs/taylor_green_3d.py run --n 64 --diag-every 20 --device cuda --scheme sph_ale
  ) 2>&1 | grep -v "^Module" | tee "$OUT/tgv3d_gpu.txt"
  cp docs/tgv3d/*-64.csv "$OUT/" 2>/dev/null
fi
if [ "$TT" -gt 0 ]; then
  if [ "${SUITE:-subset}" = all ]; then
    FILES=(tests)
  else
    FILES=(tests/test_operators.py tests/test_speed_paths.py tests/test_wcsph.py tests/test_shallow_water.py
           tests/test_kernels.py)
  fi
  echo "== CUDA tests: ${FILES[*]} (at most $TT s)"
  # shellcheck disable=SC2086
  WARP_SPH_DEVICE=cuda timeout "$TT" python -m pytest -q -p no:cacheprovider -rfEs ${PYTEST_ARGS:-} \
    "${FILES[@]}" 2>&1 | tee "$OUT/tests_cuda.txt" | tail -40
fi
