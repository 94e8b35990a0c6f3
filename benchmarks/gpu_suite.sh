#!/usr/bin/env bash
# Everything the GPU claims rest on, in priority order, in one command on the GPU machine
# (PYTHONPATH must hold Warp and the repo):   bash benchmarks/gpu_suite.sh [BUDGET_SECONDS]
# Each part runs under `timeout`; results go to $OUT; a summary is printed last.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
budget=${1:-540}
t0=$(date +%s)
left() { echo $(( budget - ($(date +%s) - t0) )); }
part() {  # part NAME MAX_SECONDS command...
  local name=$1 max=$2; shift 2
  local l; l=$(left); (( l < 20 )) && { echo "== $name: skipped (budget)" | tee -a "$OUT/summary.txt"; return; }
  (( max > l )) && max=$l
  echo "== $name (limit ${max}s)"
  timeout "$max" "$@" > "$OUT/$name.txt" 2>&1; local rc=$?
  echo "== $name: rc=$rc, $(( $(date +%s) - t0 ))s elapsed" | tee -a "$OUT/summary.txt"
  grep -v '^{\|^Module\|^Warp\|^   ' "$OUT/$name.txt" | tail -12 >> "$OUT/summary.txt"
}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$OUT/summary.txt"
date -u +%FT%TZ >> "$OUT/summary.txt"
part graph_probe 40 python benchmarks/graph_probe.py
if grep -q "FAIL" "$OUT/graph_probe.txt"; then
  echo "== conditional graph nodes fail for some body: checking a graph of the full step" | tee -a "$OUT/summary.txt"
fi
part graph_try 60 python -c "
import warp as wp; wp.config.quiet=True
from warpgran import scene as sc; from warpgran.simulation import Simulation
sim = Simulation(sc.load('warpgran/scenes/demo.toml'), device='cuda:0'); sim.run(400); print('graph step ok')"
grep -q "graph step ok" "$OUT/graph_try.txt" || export WARPGRAN_GRAPH=0
echo "WARPGRAN_GRAPH=${WARPGRAN_GRAPH:-1}" | tee -a "$OUT/summary.txt"
part gpu_check 150 python benchmarks/gpu_check.py --devices cuda:0 --steps 400 --save "$OUT/gpu_pos.npz"
part bench2d 150 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 10000,100000,1000000 --settle 3000 --chunk 200 --repeat 5 --json "$OUT/bench2d.json"
part bench3d 100 python benchmarks/bench.py --device cuda:0 --dims 3 --sizes 100000,1000000 --settle 2000 --chunk 200 --repeat 5 --json "$OUT/bench3d.json"
part vs_warp 120 python benchmarks/vs_warp_example.py --device cuda:0 --sizes 32x64x32,72x128x64 --frames 20 --steps 5000 --settle 2000 --json "$OUT/vs_warp.json"
part restart_cuda 150 env WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -q -x -p no:cacheprovider tests/test_restart.py -k sig
part bench_prec 100 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 1000000 --precision float32,mixed,float64 --settle 2000 --chunk 200 --repeat 5 --json "$OUT/bench_prec.json"
part tests_cuda 200 python -m pytest -q -x -p no:cacheprovider tests/test_verification.py -k cuda
echo; cat "$OUT/summary.txt"
