#!/usr/bin/env bash
# Everything the GPU claims rest on, in one command on the GPU machine (PYTHONPATH set to Warp + repo):
#   bash benchmarks/gpu_suite.sh PART   (PART: check | tests | bench | peers | all)
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
part=${1:-all}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$OUT/card.txt"
if [[ $part == check || $part == all ]]; then
  python benchmarks/gpu_check.py --steps 400 --json "$OUT/gpu_check.json" 2>&1 | grep -v "^Module" | tee "$OUT/gpu_check.txt"
fi
if [[ $part == tests || $part == all ]]; then
  python -m pytest -q -x -p no:cacheprovider tests/test_verification.py -k "cuda" 2>&1 | tail -15 | tee "$OUT/tests_cuda.txt"
  WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -q -x -p no:cacheprovider tests/test_restart.py -k "sig" 2>&1 | tail -5 | tee "$OUT/restart_cuda.txt"
fi
if [[ $part == bench || $part == all ]]; then
  python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 10000,100000,1000000,4000000 --settle 3000 --chunk 200 --repeat 5 --json "$OUT/bench2d.json" 2>&1 | grep -v "^{" | tee "$OUT/bench2d.txt"
  python benchmarks/bench.py --device cuda:0 --dims 3 --sizes 100000,1000000 --settle 3000 --chunk 200 --repeat 5 --json "$OUT/bench3d.json" 2>&1 | grep -v "^{" | tee "$OUT/bench3d.txt"
  python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 1000000 --precision float64 --settle 3000 --chunk 200 --repeat 5 --json "$OUT/bench2d_f64.json" 2>&1 | grep -v "^{" | tee "$OUT/bench2d_f64.txt"
fi
if [[ $part == peers || $part == all ]]; then
  python benchmarks/vs_warp_example.py --device cuda:0 --sizes 32x64x32,72x128x64 --frames 20 --steps 5000 --settle 3000 --json "$OUT/vs_warp.json" 2>&1 | grep -v "^\[" | tee "$OUT/vs_warp.txt"
fi
