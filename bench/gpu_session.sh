#!/bin/bash
# One device-machine call: assemble Warp (carried in two parts), install warp-sph, then benchmarks and the CUDA
# test run. Usage (on the device machine, after .gpu/warp-part-aa was copied to /tmp/wp by an earlier call):
#   bash bench/gpu_session.sh [bench-seconds] [test-seconds]
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT" /tmp/site /tmp/wp
if [ ! -f /tmp/site/warp/__init__.py ]; then
  cp .gpu/warp-part-ab /tmp/wp/ && cat /tmp/wp/warp-part-* | xz -d | tar -x -C /tmp/site || { echo "assembling warp failed"; exit 3; }
fi
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1
pip install -q --no-index --no-deps --no-build-isolation --target /tmp/site --upgrade . .whl/*.whl >"$OUT/pip.log" 2>&1 \
  || { echo "pip install failed"; tail -20 "$OUT/pip.log"; exit 3; }
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv | tee "$OUT/gpu.txt"
python -c "import warp as wp; wp.init(); print(wp.__version__, wp.get_device('cuda:0').name)"
B=${1:-300}; T=${2:-200}
shift 2 2>/dev/null
for cmd in "$@"; do echo "== $cmd"; timeout "$B" bash -c "$cmd" 2>&1 | tee -a "$OUT/bench.txt"; done
if [ "$T" -gt 0 ]; then
  echo "== CUDA tests ($T s at most)"
  WARP_SPH_DEVICE=cuda timeout "$T" python -m pytest -q -p no:cacheprovider tests 2>&1 | tail -40 | tee "$OUT/tests_cuda.txt"
fi
