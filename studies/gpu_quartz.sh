#!/usr/bin/env bash
# On the GPU machine (Warp on PYTHONPATH): the batching benchmark (optional) and the quartz study spec within a
# wall budget; results copied under $OUT. A rerun on the warm machine continues the study from /tmp/sq.
#   bash studies/gpu_quartz.sh BUDGET_SECONDS [bench]
set -u
export PYTHONUNBUFFERED=1
budget=$1; start=$(date +%s)
if [ "${2:-}" = bench ]; then
  timeout 200 python benchmarks/batch_bench.py --device cuda:0 --steps 2000 --warm 400 --copies 64 --small 256 \
    --serial 4 --json "$OUT/batch_bench.json" > "$OUT/bench.log" 2>&1
  tail -12 "$OUT/bench.log"
fi
left=$(( budget - ($(date +%s) - start) - 20 ))
python -m warpgran.cli study studies/specs/quartz_gpu.toml --device cuda:0 --out /tmp/sq --wall-limit "$left" \
  > "$OUT/study.log" 2>&1
echo "study rc $?"
mkdir -p "$OUT/sq"
(cd /tmp/sq && find . \( -name '*.json' -o -name '*.md' -o -name '*.png' -o -name vbar.npz -o -name profiles.h5 \) \
  -not -name 'batch.ckpt*' -print0 | xargs -0 -r cp --parents -t "$OUT/sq")
grep -v "%|" "$OUT/study.log" | tail -30
