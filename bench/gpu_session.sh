#!/bin/bash
# One device-machine call (after an earlier call copied .gpu/warp-part-aa to /tmp/wp): assemble Warp, install
# warp-sph (registers the entry points), print the GPU, run the GPU targets, then the CUDA tests.
#   bash bench/gpu_session.sh [targets-seconds] [tests-seconds] [extra targets.py arguments...]
# Everything is written under $OUT (targets_gpu.txt / .json, tests_cuda.txt, pip.log, gpu.txt).
set -u
OUT=${OUT:-/tmp/out}
TB=${1:-300}; TT=${2:-180}; shift 2 2>/dev/null || shift $#
mkdir -p "$OUT" /tmp/site /tmp/wp
if [ ! -f /tmp/site/warp/__init__.py ]; then
  cp .gpu/warp-part-ab /tmp/wp/ && cat /tmp/wp/warp-part-* | xz -d | tar -x -C /tmp/site \
    || { echo "step failed: assembling warp from the two parts"; exit 3; }
fi
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1
pip install -q --no-index --no-deps --no-build-isolation --target /tmp/site --upgrade . .whl/*.whl >"$OUT/pip.log" 2>&1 \
  || { echo "step failed: pip install"; tail -20 "$OUT/pip.log"; exit 3; }
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv | tee "$OUT/gpu.txt"
timeout "$TB" python bench/targets.py gpu --json "$OUT/targets_gpu.json" "$@" 2>&1 | tee "$OUT/targets_gpu.txt"
if [ "$TT" -gt 0 ]; then
  echo "== CUDA tests (at most $TT s)"
  WARP_SPH_DEVICE=cuda timeout "$TT" python -m pytest -q -p no:cacheprovider -rf \
    tests/test_operators.py tests/test_speed_paths.py tests/test_wcsph.py tests/test_shallow_water.py \
    tests/test_kernels.py 2>&1 | tee "$OUT/tests_cuda.txt" | tail -30
fi
