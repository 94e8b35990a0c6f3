#!/usr/bin/env bash
# On the GPU machine: run study groups of studies/t1_quartz.py within a wall budget, results under $OUT.
#   bash studies/gpu_t1.sh WALL_SECONDS GROUP [GROUP ...]
# Work lives in /tmp/t1q (kept while the machine is warm: a rerun continues from the checkpoints); $OUT gets the
# rows, v(t) and profiles of every run (not the prepared states or checkpoints).
set -u
export PYTHONUNBUFFERED=1
budget=$1; shift
start=$(date +%s)
for g in "$@"; do
  left=$(( budget - ($(date +%s) - start) ))
  [ "$left" -lt 30 ] && { echo "no time left for $g"; break; }
  python studies/t1_quartz.py --group "$g" --device cuda:0 --out /tmp/t1q --wall $(( left - 25 )) || true
done
mkdir -p "$OUT/t1q"
(cd /tmp/t1q && find . \( -name rows.json -o -name vbar.npz -o -name profiles.h5 \) -print0 | \
   xargs -0 -r cp --parents -t "$OUT/t1q")
echo "saved: $(find "$OUT/t1q" -type f | wc -l) files"
