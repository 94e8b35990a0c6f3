#!/usr/bin/env bash
# One short GPU call (Warp on PYTHONPATH): a study spec within a wall budget, then the batching benchmark in the
# seconds kept for it; what comes back is packed into few files under $OUT (the device tool returns at most 8).
#   bash studies/gpu_study.sh BUDGET_SECONDS [SPEC] [BENCH_SECONDS]     (DEVICE=cpu for a check here)
# Default spec: studies/specs/quartz_lease.toml; BENCH_SECONDS default 60 (0: no benchmark). A rerun on the warm
# machine continues the study from /tmp/sq.
set -u
export PYTHONUNBUFFERED=1
budget=$1; spec=${2:-studies/specs/quartz_lease.toml}; bench=${3:-60}
dev=${DEVICE:-cuda:0}
start=$(date +%s)
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$OUT/card.txt" 2>&1
date -u +%FT%TZ >> "$OUT/card.txt"
left=$(( budget - bench - 20 ))
python -m warpgran.cli study "$spec" --device "$dev" --out /tmp/sq --wall-limit "$left" --quiet \
  > "$OUT/study.log" 2>&1
echo "study rc $? (wall limit $left s, $(( $(date +%s) - start )) s)"
tar czf "$OUT/study.tgz" -C /tmp/sq --exclude='*.ckpt*' --exclude='*.lock' . 2>/dev/null
left=$(( budget - ($(date +%s) - start) - 5 ))
if [ "$bench" -gt 0 ] && [ "$left" -gt 15 ]; then
  timeout "$left" python benchmarks/batch_bench.py --device "$dev" --steps 2000 --warm 400 --copies 64 --small 256 \
    --serial 4 --json "$OUT/batch_bench.json" > "$OUT/bench.log" 2>&1
  echo "bench rc $? ($left s allowed)"
fi
cat "$OUT/card.txt"; tail -9 "$OUT/bench.log" 2>/dev/null
grep -v "%|" "$OUT/study.log" | tail -25
