#!/usr/bin/env bash
# The GPU measurements, in one command on the GPU machine (PYTHONPATH must hold Warp and the repo):
#     bash benchmarks/gpu_suite.sh BUDGET_SECONDS [PART ...]      (no PART: all, in the order below)
#     bash benchmarks/gpu_suite.sh 1000 targets                    (every GPU target of issue 5, then their table)
#     bash benchmarks/gpu_suite.sh 560 batch_bench study             (issue 13: batching targets, then the quartz study)
#     STUDY_SPEC=studies/specs/quartz_lease.toml bash benchmarks/gpu_suite.sh 240 study batch_bench   (a short lease)
#     BEFORE=.gpu/before bash benchmarks/gpu_suite.sh 560 before_after   (issue 15: the tree before the split, same card)
#     bash benchmarks/gpu_suite.sh 560 paper_flow                    (issue 14: 4 seeds + steady slopes; a rerun continues)
#     STUDY_SPEC=studies/specs/variants_gpu.toml STUDY_FLAGS="--scheme fused" bash benchmarks/gpu_suite.sh 300 study
#                                                                    (issue 14 item 5: the model variants at 24 d)
#     bash benchmarks/gpu_suite.sh 560 bench_sort                    (issue 19: spatial sorting at 1M grains, before/after)
#     bash benchmarks/gpu_suite.sh 560 trade                         (issue 16: the trade study, 24 d at 20 deg; a rerun continues)
#     FROM="trade=.gpu/trade_prev.tgz" TRADE_RERUN="dt0.05 dt0.2 dt0.3" bash benchmarks/gpu_suite.sh 590 trade
#                                                                    (continue an earlier machine's trade study)
#     FROM="trade=.gpu/trade_prev.tgz" TRADE_RERUN=reference TRADE_VARIANTS="reference_replica,tangential_viscous,inertia_disk" \
#         bash benchmarks/gpu_suite.sh 590 trade    (the replica, the reference again on today's code, the last two variants)
#     KEEP_CKPT=1 PF_S=500 bash benchmarks/gpu_suite.sh 590 paper_flow, then on a fresh machine (paper.tgz of that
#     call's results carried as .gpu/paper.tgz): FROM="paper=.gpu/paper.tgz" KEEP_CKPT=1 ... paper_flow (continues)
#     STUDY_SPEC=studies/specs/hstop_gpu.toml bash benchmarks/gpu_suite.sh 300 study   (h_stop(theta), 60 thin runs, ~4 min)
# Warp in one call: `bash benchmarks/gpu_bundle.sh` here packs it into .gpu/one (62 MB), then carry [".gpu/one"] with
#     mkdir -p /tmp/site && xz -d < .gpu/one/warp.tar.xz | tar x -C /tmp/site && export PYTHONPATH=/tmp/site:$PWD && ...
# Each part runs under `timeout` within the budget; logs and JSON go to $OUT; a summary is printed last, ending
# with issue 5's targets against what was measured (benchmarks/targets.py).
# Warp's CUDA binaries compiled here without a GPU (`python benchmarks/kernel_cache.py --out .gpu/one/kcache.tar.xz`,
# ~30 s, 87 kB; for the study's feature set) load from the kernel cache on the card instead of compiling there; a
# module changed since is compiled as usual. Not yet tried on a card.
set -uo pipefail
export PYTHONUNBUFFERED=1
if [ -f .gpu/one/kcache.tar.xz ] && [ -z "${WARP_CACHE_PATH:-}" ]; then
  mkdir -p /tmp/wgk && xz -d < .gpu/one/kcache.tar.xz | tar x -C /tmp/wgk && export WARP_CACHE_PATH=/tmp/wgk
fi
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
budget=${1:-540}; shift || true
t0=$(date +%s)
left() { echo $(( budget - ($(date +%s) - t0) )); }
part() {  # part NAME MAX_SECONDS command...
  local name=$1 max=$2; shift 2
  local l; l=$(left); (( l < 20 )) && { echo "== $name: skipped (budget)" | tee -a "$OUT/summary.txt"; return; }
  (( max > l )) && max=$l
  echo "== $name (limit ${max}s)"
  timeout "$max" "$@" > "$OUT/$name.txt" 2>&1; local rc=$?
  echo "== $name: rc=$rc, $(( $(date +%s) - t0 ))s elapsed" | tee -a "$OUT/summary.txt"
  grep -v '^{\|^Module\|^Warp\|^   \|^\[' "$OUT/$name.txt" | tail -14 >> "$OUT/summary.txt"
}
KEEP=${KEEP:-/tmp/wg}  # files that later calls on the same (warm) machine reuse: prepared layers, steady states
mkdir -p "$KEEP"
keep_tar() {  # keep_tar NAME DIR: DIR's results into $OUT as NAME_key.tgz (JSON, Markdown, figures: small, always
  # back) and NAME.tgz (all but checkpoints, prepared states and batch work folders: HDF5 profiles, in pieces below);
  # KEEP_CKPT=1: NAME.tgz holds them too, so that another machine continues the runs (FROM below)
  local name=$1 dir=$2
  local skip=(--exclude='*.ckpt*' --exclude='prepared.npz' --exclude='./work')
  [ "${KEEP_CKPT:-0}" = 1 ] && skip=()
  (cd "$dir" && find . -type f \( -name '*.json' -o -name '*.md' -o -name '*.png' -o -name '*.txt' \) \
     ! -path './work/*' | tar czf "$OUT/${name}_key.tgz" -T - \
   && tar czf "$OUT/$name.tgz" ${skip[@]+"${skip[@]}"} --exclude='*.lock' --exclude='*.tmp' .)
}
other_archive() {  # other_archive NAME PART: refuse (status 1) an archive NAME that another part writes into $OUT
  local taken
  case $2 in study) taken="${PF_DIR:-paper} trade" ;; paper_flow) taken="${STUDY_DIR:-study} trade" ;; esac
  local t; for t in $taken; do if [ "$1" = "$t" ]; then
    echo "== $2: skipped: its archive name $1 is another part's (set STUDY_DIR / PF_DIR apart)" | tee -a "$OUT/summary.txt"
    return 1; fi; done
}
# FROM="paper=.gpu/paper.tgz trade=.gpu/trade.tgz": an earlier call's NAME.tgz (KEEP_CKPT=1 for checkpoints),
# unpacked into an empty $KEEP/DIR before the parts run, so that a fresh machine continues where that call stopped
for spec in ${FROM:-}; do
  d=${spec%%=*}; a=${spec#*=}
  if [ -d "$KEEP/$d" ] && [ -n "$(ls -A "$KEEP/$d")" ]; then echo "FROM $a: $KEEP/$d not empty, kept" >> "$OUT/summary.txt"
  else mkdir -p "$KEEP/$d" && tar xzf "$a" -C "$KEEP/$d" && echo "FROM $a: unpacked into $KEEP/$d" >> "$OUT/summary.txt"; fi
done
CT="python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out $KEEP/chute"
CT9="python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e9 --out $KEEP/chute_e9"
run_part() {
  case $1 in
    graph_try) part graph_try 60 python -c "
import warp as wp; wp.config.log_level = wp.LOG_WARNING
from warpgran import scene as sc; from warpgran.simulation import Simulation
sim = Simulation(sc.load('warpgran/scenes/demo.toml'), device='cuda:0'); sim.run(400)
print('graph step ok, segment', sim.solver.segment, 'rebuilds', sim.solver.rebuilds)" ;;
    latency_probe) part latency_probe 150 python benchmarks/latency_probe.py --device cuda:0 --json "$OUT/latency_probe.json" ;;
    targets)  # every GPU target of issue 5 (~15 minutes: more than one 10-minute call of the shared machine)
      local q; for q in latency_probe bench2d bench3d bench_prec vs_warp headline_mixed; do run_part "$q"; done ;;
    flow_latency) part flow_latency 150 python benchmarks/flow_latency.py --device cuda:0 --json "$OUT/flow_latency.json" \
        $( [ -f /tmp/wg_probe_prepared.npz ] && echo --prepared /tmp/wg_probe_prepared.npz ) ;;
    flow_latency_paper) part flow_latency_paper 220 python benchmarks/flow_latency.py --device cuda:0 --youngs-modulus 1.31e10 \
        --precision ${FL_PRECISION:-float64,mixed} --schemes ${FL_SCHEMES:-per_contact,fused,two_pass} --shear ${FL_SHEAR:-1,0} --json "$KEEP/flow_latency_paper.json" $( [ -f /tmp/wg_probe_prepared.npz ] && echo --prepared /tmp/wg_probe_prepared.npz ) ;;
    rebuild_criterion) part rebuild_criterion 120 python benchmarks/rebuild_criterion.py --device cuda:0 \
        --steady "$KEEP/chute/steady_s1.npz" --youngs-modulus 1e8 --steps 20000 ;;
    gpu_check) part gpu_check 100 python benchmarks/gpu_check.py --devices cuda:0 --steps 400 --save "$OUT/gpu_pos.npz" ;;
    bench2d) part bench2d 150 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 10000,1000000 --settle 100000 --chunk 1000 --repeat 5 --json "$OUT/bench2d.json" ;;
    bench_schemes) part bench_schemes 240 python benchmarks/bench.py --device cuda:0 --dims ${BS_DIMS:-2,3} --sizes ${BS_SIZES:-10000,100000,1000000} --settle 40000 --chunk 1000 --repeat 3 --schemes per_contact,fused,two_pass --json "$OUT/bench_schemes.json" ;;
    bench3d) part bench3d 120 python benchmarks/bench.py --device cuda:0 --dims 3 --sizes 1000000 --settle 60000 --chunk 1000 --repeat 3 --json "$OUT/bench3d.json" ;;
    bench_sort)  # issue 19: spatial sorting at 1M grains, unsorted baseline and sorted on the same bed, lattice order then shuffled
      part bench_sort2d 200 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 1000000 --settle 100000 --chunk 1000 --repeat 5 --sort-every 0,1000,0 --json "$OUT/bench_sort2d.json"
      part bench_sort2d_shuffled 200 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 1000000 --settle 100000 --chunk 1000 --repeat 5 --sort-every 0,1000,0 --shuffle --json "$OUT/bench_sort2d_shuffled.json"
      part bench_sort3d 200 python benchmarks/bench.py --device cuda:0 --dims 3 --sizes 1000000 --settle 60000 --chunk 1000 --repeat 3 --sort-every 0,1000,0 --shuffle --json "$OUT/bench_sort3d.json" ;;
    bench_prec) part bench_prec 150 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 1000000 --precision float32,float64 --settle 100000 --chunk 1000 --repeat 3 --json "$OUT/bench_prec.json" ;;
    vs_warp) part vs_warp 120 python benchmarks/vs_warp_example.py --device cuda:0 --sizes 32x64x32,72x128x64 --frames 20 --steps 5000 --settle 2000 --json "$OUT/vs_warp.json" ;;
    tests_cuda)  # every CUDA-capable test (tests/conftest.py: marker "device") on the card; -rA names each that passed
      part tests_cuda 540 env WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -q -p no:cacheprovider -m device -rA \
        --junitxml="$OUT/tests_cuda.xml" ;;
    tests_new)  # the device tests of the newest engine pieces, before a science part relies on them (~2 min):
      # the tiled scheme against fused, the replayed last-good copy, a batch's profiles sampled in one launch
      part tests_new 150 env WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -q -x -p no:cacheprovider -rA \
        tests/test_tiled.py tests/test_batch.py -k "device or replayed or one_launch" ;;
    schemes_cuda) part schemes_cuda 150 python -m pytest -q -x -p no:cacheprovider tests/test_run.py -k "schemes and cuda" ;;
    restart_cuda) part restart_cuda 100 env WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -q -x -p no:cacheprovider tests/test_restart.py -k sig ;;
    chute_prepare) part chute_prepare 200 $CT --verbose prepare ;;
    chute_rest) part chute_rest 60 $CT rest ;;
    chute_accel) part chute_accel 300 $CT accel ;;
    chute_decel) part chute_decel 200 $CT decel ;;
    chute_repose) part chute_repose 300 $CT repose ;;
    fig_paper) part fig_paper 300 python docs/figures/make_small_figures.py run --scene paper_fig2 --device cuda:0 --youngs-modulus 1e8 --t-accel 160 --t-decel 15 --every 1.0 --dy 2 --h5 "$OUT/paper_fig2.h5" ;;
    chute_seeds) for sd in 2 3; do part chute_prepare_s$sd 60 $CT --seed $sd prepare; part chute_accel_s$sd 250 $CT --seed $sd accel; done
      part chute_ensemble 60 $CT --seeds 1,2,3 ensemble ;;
    chute_e9) part chute_e9_prepare 100 $CT9 prepare; part chute_e9_accel 330 $CT9 accel ;;
    headline_best)  # the headline run with the fastest float64 flow variant of flow_latency_paper (this machine)
      local args; args=$(python -c "
import json
rows = [x for x in json.load(open('$KEEP/flow_latency_paper.json'))['rows'] if x['precision'] == 'float64' and x['regime'] == 'flow']
r = min(rows, key=lambda x: x['us_per_step'])
print(f\"--scheme {r['scheme']} --cell-list {int(r['cell_list'])} --shear {int(r['shear_reference'])}\")" 2>/dev/null || echo "")
      echo "headline with: $args" | tee -a "$OUT/summary.txt"
      part headline 420 python benchmarks/headline.py --device cuda:0 --json "$OUT/headline.json" $args ${HL_ARGS:-} \
        $( [ -f /tmp/wg_probe_prepared.npz ] && echo --prepared /tmp/wg_probe_prepared.npz ) ;;
    headline_mixed)  # the headline run in mixed precision (float32 forces, compensated positions, float64 velocities), best variant
      part headline_mixed 420 python benchmarks/headline.py --device cuda:0 --json "$OUT/headline_mixed.json" --precision mixed \
        --scheme per_contact --cell-list 1 --shear 1 $( [ -f /tmp/wg_probe_prepared.npz ] && echo --prepared /tmp/wg_probe_prepared.npz ) ;;
    headline) part headline 420 python benchmarks/headline.py --device cuda:0 --json "$OUT/headline.json" ${HL_ARGS:-} \
        $( [ -f /tmp/wg_probe_prepared.npz ] && echo --prepared /tmp/wg_probe_prepared.npz ) ;;
    batch_bench)  # issue 13's batching targets: 64 x 96 d, 256 x 12 d against serial, a batch of one
      # (BB_COPIES, BB_SERIAL, BB_SCHEMES: e.g. BB_SCHEMES=fused,tiled,per_contact times the 96 d layer per scheme)
      part batch_bench 200 python benchmarks/batch_bench.py --device cuda:0 --steps 4000 --warm 1000 \
        --copies ${BB_COPIES:-64} --small 256 --serial ${BB_SERIAL:-16} --schemes "${BB_SCHEMES:-}" \
        --json "$OUT/batch_bench.json" ;;
    study)  # a study spec (default: the quartz set that one lease affords) within what is left; a rerun continues
      # STUDY_DIR: the folder under $KEEP and the archive's name (default study), one per spec on one machine
      local l sd=${STUDY_DIR:-study}; l=$(( $(left) - 30 )); (( l > ${STUDY_S:-540} )) && l=${STUDY_S:-540}
      other_archive "$sd" study || return
      part study $(( l + 20 )) python -m warpgran.cli study ${STUDY_SPEC:-studies/specs/quartz_gpu.toml} --device cuda:0 \
        --out "$KEEP/$sd" --wall-limit "$l" --quiet ${STUDY_FLAGS:-}
      keep_tar "$sd" "$KEEP/$sd" ;;
    trade)  # issue 16: the flow-level trade study (one knob at a time against quartz float64), 24 d at 20 deg
      # an earlier call's runs: FROM="trade=ARCHIVE" (its finished batches are skipped); TRADE_RERUN: variants
      # whose rows are set aside (VARIANT/rows.json -> rows_before_rerun.json, for the comparison of the two) so
      # that they run again (e.g. "dt0.05 dt0.2"), once per machine
      # the marker lives beside $KEEP/trade, not in it: an archive of $KEEP/trade (FROM) must not carry it to
      # another machine, where it would skip that machine's rerun
      if [ -n "${TRADE_RERUN:-}" ] && [ "$(cat "$KEEP/.trade_rerun_done" 2>/dev/null)" != "$TRADE_RERUN" ]; then
        local v w n; for v in $TRADE_RERUN; do w="$KEEP/trade/${TRADE_SCENE:-h24_th20}/$v"
          [ -f "$w/rows.json" ] || continue
          if [ -f "$w/rows_before_rerun.json" ]; then  # an earlier rerun's set-aside rows: kept, numbered
            n=1; while [ -f "$w/rows_before_rerun.$n.json" ]; do n=$((n + 1)); done
            mv "$w/rows_before_rerun.json" "$w/rows_before_rerun.$n.json"; fi
          mv "$w/rows.json" "$w/rows_before_rerun.json"; done
        mkdir -p "$KEEP/trade" && echo "$TRADE_RERUN" > "$KEEP/.trade_rerun_done"
      fi
      local l; l=$(( $(left) - 60 )); (( l > ${TRADE_S:-540} )) && l=${TRADE_S:-540}
      (( l < 30 )) && { echo "== trade: skipped (budget)" | tee -a "$OUT/summary.txt"; return; }
      part trade $(( l + 30 )) python -m warpgran.studies.speed_accuracy --knobs ${TRADE_SCENE:-h24_th20} \
        --device cuda:0 --out "$KEEP/trade" --wall "$l" --seeds ${TRADE_SEEDS:-1,2,3} \
        $( [ -n "${TRADE_VARIANTS:-}" ] && echo --variants "$TRADE_VARIANTS" )
      part trade_analysis 120 python -m warpgran.studies.speed_accuracy --analyze "$KEEP/trade" \
        --figure "$KEEP/trade/pareto.png" --table "$KEEP/trade/table.md" --runs "$KEEP/trade/runs.json"
      [ -n "${TRADE_RERUN:-}" ] && part trade_rerun 60 python -m warpgran.studies.speed_accuracy \
        --compare-rerun "$KEEP/trade"  # did the rerun reproduce the rows it replaced (bit for bit)?
      keep_tar trade "$KEEP/trade" ;;
    paper_flow)  # issue 14: the paper's flow at quartz stiffness, 4 seeds (17 -> 0 deg) + steady 18-20 deg, one batch
      # PF_STEADY=none: the seeds alone (no steady slopes); PF_PRECISION=float64 for the float64 counterpart;
      # PF_TILT="0.1,0.2": the tilt protocol at those rates [deg/s] in the same batch (theta_sr, theta_r);
      # PF_SEEDS=none: no 17-deg seeds (e.g. the tilt runs alone); PF_DIR: the batch's folder under $KEEP and the
      # name of its archive (default paper): a second batch on the same machine needs its own, and not the name
      # of another part's archive (study, trade, ...)
      local pd=${PF_DIR:-paper}
      other_archive "$pd" paper_flow || return
      # the batch's wall limit counts its whole call; 60 s for writing the profiles, 30 s for the summaries below
      local l; l=$(( $(left) - 90 )); (( l > ${PF_S:-500} )) && l=${PF_S:-500}
      (( l < 30 )) && { echo "== paper_flow: skipped (budget)" | tee -a "$OUT/summary.txt"; return; }
      local seeds=${PF_SEEDS:-1,2,3,4} steady=${PF_STEADY:-18,19,20}
      [ "$seeds" = none ] && seeds=""
      [ "$steady" = none ] && steady=""
      part paper_flow $(( l + 60 )) python -m warpgran.studies.paper_flow batch --device cuda:0 --out "$KEEP/$pd" \
        --seeds "$seeds" --steady "$steady" --tilt-rates "${PF_TILT:-}" --precision "${PF_PRECISION:-mixed}" \
        --scheme "${PF_SCHEME:-fused}" --wall-limit "$l" ${PF_ARGS:-}
      local r; for r in "$KEEP/$pd"/*/profiles.h5; do
        python -m warpgran.studies.paper_flow summarize "$r" --out "${r%/profiles.h5}.summary.json" \
          --label "$(basename "${r%/profiles.h5}")" >> "$OUT/paper_flow.txt" 2>&1; done
      (  # the tilt runs' angles; the seeds' mean +/- std and the paper's table (with the steady slopes and angles)
        cd "$KEEP/$pd" || exit
        PF="python -m warpgran.studies.paper_flow"
        ls tilt*.summary.json >/dev/null 2>&1 && $PF repose tilt*.summary.json --out repose.json
        ls flow_*.summary.json >/dev/null 2>&1 || exit 0
        $PF combine flow_*.summary.json --out combined.json
        $PF table combined.json --steady $(ls steady_*.summary.json 2>/dev/null) flow_*_s1_*.summary.json \
          $( [ -f repose.json ] && echo --repose repose.json ) --out table.md && cat table.md
      ) >> "$OUT/paper_flow.txt" 2>&1
      keep_tar "$pd" "$KEEP/$pd"
      tail -22 "$OUT/paper_flow.txt" >> "$OUT/summary.txt" ;;
    before_after)  # the same probes from an older tree (BEFORE, e.g. git archive cc06303 unpacked under .gpu/before)
      local tree=${BEFORE:-.gpu/before} k
      [ -d "$tree/warpgran" ] || { echo "== before_after: no tree at $tree" | tee -a "$OUT/summary.txt"; return; }
      # alternated, twice, on the same card, all four on the one layer the first probe sediments (both trees read
      # chute.prepare's npz): the layer is not a difference between the trees
      local prep=/tmp/wg_probe_prepared.npz
      for k in 1 2; do
        part latency_after_$k 120 python benchmarks/latency_probe.py --device cuda:0 --json "$OUT/latency_after_$k.json" \
          $( [ -f $prep ] && echo --prepared $prep )
        part latency_before_$k 120 env PYTHONPATH="/tmp/site:$tree" python "$tree/benchmarks/latency_probe.py" \
          --device cuda:0 --json "$OUT/latency_before_$k.json" $( [ -f $prep ] && echo --prepared $prep )
      done
      part bench_before 150 env PYTHONPATH="/tmp/site:$tree" python "$tree/benchmarks/bench.py" --device cuda:0 --dims 2 \
        --sizes 10000,1000000 --settle 40000 --chunk 1000 --repeat 3 --json "$OUT/bench_before.json"
      part bench_after 150 python benchmarks/bench.py --device cuda:0 --dims 2 --sizes 10000,1000000 --settle 40000 \
        --chunk 1000 --repeat 3 --json "$OUT/bench_after.json" ;;
    *) echo "unknown part $1" | tee -a "$OUT/summary.txt" ;;
  esac
}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$OUT/summary.txt"
date -u +%FT%TZ >> "$OUT/summary.txt"
(( $# )) || set -- graph_try flow_latency gpu_check bench2d bench3d bench_prec vs_warp tests_cuda restart_cuda
for p in "$@"; do run_part "$p"; done
# issue 5's targets against whatever this run measured (the table is printed last)
python benchmarks/targets.py "$OUT" > "$OUT/targets.txt" 2>&1 && cat "$OUT/targets.txt" >> "$OUT/summary.txt"
for d in chute chute_e9; do [ -d "$KEEP/$d" ] && cp -r "$KEEP/$d" "$OUT/"; done
[ -f "$KEEP/flow_latency_paper.json" ] && cp "$KEEP/flow_latency_paper.json" "$OUT/"
# What comes back from the GPU machine: at most 8 files of at most 16 MiB, 64 MiB together (device README). So:
# summary.txt; key.tgz (every JSON, Markdown, text and figure file, the *_key.tgz of the parts included: small);
# results.tgz (everything), cut into 15 MiB pieces results.tgz.part_aa, _ab, ... when larger (rejoin with
# `cat results.tgz.part_* > results.tgz`), at most 4 pieces; a larger archive stays on the machine as
# $KEEP/results.tgz for a follow-up call on the warm machine, and the summary says so.
(cd "$OUT" && find . -type f ! -name summary.txt > /tmp/wg_list \
   && grep -E '\.(json|md|txt|png|xml)$|_key\.tgz$' /tmp/wg_list | tar czf /tmp/wg_key.tgz -T - \
   && tar czf "$KEEP/results.tgz" -T /tmp/wg_list && xargs rm -f < /tmp/wg_list \
   && find . -mindepth 1 -type d -empty -delete && mv /tmp/wg_key.tgz key.tgz)
size=$(stat -c %s "$KEEP/results.tgz")
if (( size <= 15 * 1048576 )); then cp "$KEEP/results.tgz" "$OUT/results.tgz"
elif (( size <= 60 * 1048576 )); then split -b 15m "$KEEP/results.tgz" "$OUT/results.tgz.part_"
else echo "results.tgz: $(( size / 1048576 )) MiB, too large to come back: left at $KEEP/results.tgz" >> "$OUT/summary.txt"
fi
echo; cat "$OUT/summary.txt"
