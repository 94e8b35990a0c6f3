#!/usr/bin/env bash
# One study through the Dask executor on one GPU and on every GPU of the host (issue 21), run as a user runs it
# on a cluster: a scheduler (`dask scheduler`), one worker per GPU (`dask worker ADDRESS --resources GPU=1
# --nthreads 1`, CUDA_VISIBLE_DEVICES=k so that its card is its cuda:0) and `warpgran study SPEC --device cuda:0
# --dask tcp://ADDRESS`. The GPU machine has no package index: Warp and the Dask wheels travel as files.
#
#   bash benchmarks/dask_gpu.sh stash                     keep what this call carried (.gpu/a, .gpu/b, .gpu/dask)
#                                                         in /tmp/wgcarry for later calls on the warm machine
#   bash benchmarks/dask_gpu.sh BUDGET_SECONDS [PART ...]  PART: scale, kill (default: scale kill)
#
# scale: a warm-up (the kernel cache: one short batch on one worker), then the spec on 1 worker and on N workers
#        (a fresh cluster each), wall times of the sweeps, the speed-up and its bound for these batches, and per run
#        the same bits of v(t) (vbar.npz) and the same warpgran.studies.t1_analysis row (T1, beta, s, h; wall time aside).
# kill:  the spec on N workers once more; once a worker has finished a batch and runs another, its process is
#        killed (SIGKILL; workers run without a nanny, so it stays dead); checks that every run ends done, that
#        no run finished before the kill runs again, that the killed worker's batches finish on the others, and
#        that every v(t) has the bits of the 1-worker sweep (needs scale's 1-worker sweep in $WORK/one).
# Parts run while the budget lasts (the kill part is skipped, saying so, when what is left is under twice the
# N-worker sweep): run `bash benchmarks/dask_gpu.sh BUDGET kill` in a later call on the same warm machine.
#
# Environment: DEVICE=cuda (default) or cpu (CPU workers: the script's proof on a machine without GPUs);
# WORKERS (default: the GPUs of `nvidia-smi -L`; on the CPU 2); SPEC (default studies/specs/dask_gpu.toml, on the
# CPU studies/specs/dask_cpu.toml); WORK=/tmp/daskgpu (study folders, logs); OUT (what comes back: dask_gpu.txt,
# compare.json, killed.json); PY=python3; DASK_PORT=0 (the schedulers' port; 0: any free one).
# Warp: imported as installed, or unpacked from the carried parts (../shared/gpu/make-bundle.sh: .gpu/a/part_aa,
# .gpu/b/part_ab, 82 MB together: more than one call carries, hence `stash`). Dask: the wheels of
# benchmarks/dask_bundle.sh (.gpu/dask, 5 MB) installed into /tmp/dasksite (pip --no-index, or unzipped without
# pip) when this Python is 3.12, else the distributed already installed. A later session, two calls:
#   run(carry=[".gpu/a", ".gpu/dask"], command="bash benchmarks/dask_gpu.sh stash")
#   run(carry=[".gpu/b"], kind="nvidia-h100-x4", command="bash benchmarks/dask_gpu.sh 570")  (same warm machine)
set -uo pipefail
cd "$(dirname "$0")/.." || exit 2
export PYTHONUNBUFFERED=1
ROOT=$PWD
PY=${PY:-python3}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
WORK=${WORK:-/tmp/daskgpu}; mkdir -p "$WORK"
CARRY=/tmp/wgcarry
LOG="$OUT/dask_gpu.txt"
say() { echo "$*" | tee -a "$LOG"; }

stash() {
  mkdir -p "$CARRY"
  local d
  for d in a b dask; do
    [ -d ".gpu/$d" ] || continue
    rm -rf "${CARRY:?}/$d" && cp -r ".gpu/$d" "$CARRY/$d" && say "stash: .gpu/$d kept in $CARRY/$d"
  done
  [ -f .gpu/version ] && cp .gpu/version "$CARRY/version"
  say "stash: $CARRY holds: $(cd "$CARRY" && find . -type f | sort | tr '\n' ' ')"
}

setup() {
  export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
  stash > /dev/null
  if ! "$PY" -c "import warp" 2>/dev/null; then
    if [ ! -f /tmp/warpsite/.done ]; then
      if [ -f "$CARRY/a/part_aa" ] && [ -f "$CARRY/b/part_ab" ]; then
        mkdir -p /tmp/warpsite && cat "$CARRY"/a/part_* "$CARRY"/b/part_* | xz -d | tar x -C /tmp/warpsite \
          && touch /tmp/warpsite/.done || { say "setup: unpacking Warp failed"; exit 2; }
      else
        say "setup: Warp is not importable and $CARRY lacks a part (a/part_aa, b/part_ab): run 'stash' in a call" \
            "that carries .gpu/a (and .gpu/dask), then this in one that carries .gpu/b"; exit 2
      fi
    fi
    export PYTHONPATH="/tmp/warpsite:$PYTHONPATH"
  fi
  local bundle="" pyv
  for b in .gpu/dask "$CARRY/dask"; do ls "$b"/*.whl > /dev/null 2>&1 && { bundle=$b; break; }; done
  pyv=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
  if [ -n "$bundle" ] && [ "$pyv" = 3.12 ]; then
    if [ ! -f /tmp/dasksite/.done ]; then
      rm -rf /tmp/dasksite
      if "$PY" -m pip --version > /dev/null 2>&1; then
        "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/dasksite "$bundle"/*.whl
      else
        for w in "$bundle"/*.whl; do "$PY" -m zipfile -e "$w" /tmp/dasksite; done
      fi && touch /tmp/dasksite/.done || { say "setup: installing the Dask wheels of $bundle failed"; exit 2; }
    fi
    export PYTHONPATH="/tmp/dasksite:$PYTHONPATH"
    say "setup: Dask from the wheels of $bundle (in /tmp/dasksite)"
  fi
  "$PY" -c "import distributed, warp" 2>/dev/null || {
    say "setup: dask.distributed or Warp not importable with $PY (Python $pyv; Dask wheels: ${bundle:-none})"; exit 2; }
  say "setup: $("$PY" -c 'import sys, dask, distributed, warp, numpy
print(f"Python {sys.version.split()[0]}, dask {dask.__version__}, distributed {distributed.__version__},",
      f"warp {warp.__version__}, numpy {numpy.__version__}")')"
}

DEVICE=${DEVICE:-cuda}
if [ "$DEVICE" = cpu ]; then
  DEV=cpu; SPEC=${SPEC:-studies/specs/dask_cpu.toml}; WORKERS=${WORKERS:-2}
else
  DEV=cuda:0; SPEC=${SPEC:-studies/specs/dask_gpu.toml}
  WORKERS=${WORKERS:-$(nvidia-smi -L 2>/dev/null | grep -c '^GPU')}
fi
PORT=${DASK_PORT:-0}
SCHED_PID=""; WORKER_PIDS=()

start_cluster() {  # start_cluster N TAG: a scheduler and N workers (worker k: GPU k), each its own process
  local n=$1 tag=$2 k i
  rm -f "$WORK/$tag.scheduler.json"
  "$PY" -m distributed.cli.dask_scheduler --host 127.0.0.1 --port "$PORT" --no-dashboard \
    --scheduler-file "$WORK/$tag.scheduler.json" > "$WORK/$tag.scheduler.log" 2>&1 &
  SCHED_PID=$!
  for ((i = 0; i < 600; i++)); do
    [ -s "$WORK/$tag.scheduler.json" ] && break
    if ! kill -0 "$SCHED_PID" 2> /dev/null; then
      say "$tag: the scheduler did not start:"; tail -3 "$WORK/$tag.scheduler.log" | tee -a "$LOG"; exit 1
    fi
    sleep 0.1
  done
  ADDR=$("$PY" -c "import json, sys; print(json.load(open(sys.argv[1]))['address'])" "$WORK/$tag.scheduler.json")
  WORKER_PIDS=()
  for ((k = 0; k < n; k++)); do
    if [ "$DEVICE" = cpu ]; then
      "$PY" -m distributed.cli.dask_worker "$ADDR" --nthreads 1 --no-nanny --name "cpu$k" --no-dashboard \
        --memory-limit 0 --local-directory "$WORK/$tag.w$k" > "$WORK/$tag.worker$k.log" 2>&1 &
    else
      CUDA_VISIBLE_DEVICES=$k "$PY" -m distributed.cli.dask_worker "$ADDR" --nthreads 1 --no-nanny --name "gpu$k" \
        --resources GPU=1 --no-dashboard --memory-limit 0 --local-directory "$WORK/$tag.w$k" \
        > "$WORK/$tag.worker$k.log" 2>&1 &
    fi
    WORKER_PIDS+=($!)
  done
  "$PY" benchmarks/dask_check.py wait "$ADDR" "$n" --timeout 120 || { say "$tag: the cluster did not come up"; exit 1; }
}

stop_cluster() {
  local p
  for p in "${WORKER_PIDS[@]}" $SCHED_PID; do kill "$p" 2>/dev/null; done
  for p in "${WORKER_PIDS[@]}" $SCHED_PID; do wait "$p" 2>/dev/null; done
  SCHED_PID=""; WORKER_PIDS=()
}
trap stop_cluster EXIT

study() {  # study SPEC FOLDER: the command a user runs, against the running cluster; prints its wall time [s]
  rm -rf "$2"
  local t0 t1 rc
  t0=$(date +%s.%N)
  timeout "$(($(left) - 10))" "$PY" -m warpgran.cli study "$1" --device "$DEV" --dask "$ADDR" --out "$2" \
    --no-analysis --quiet > "$2.log" 2>&1
  rc=$?
  t1=$(date +%s.%N)
  if [ $rc -ne 0 ]; then
    { say "study $2: exit status $rc (124: out of budget)"; tail -20 "$2.log" | tee -a "$LOG"; } >&2
    return $rc
  fi
  python3 -c "print(f'{$t1 - $t0:.2f}')"
}

budget_start=$(date +%s)
left() { echo $((BUDGET - ($(date +%s) - budget_start))); }

part_scale() {
  local warm="$WORK/warm.toml" w1 wn
  sed -e 's/^duration = .*/duration = 0.2/' -e 's/^every = .*/every = 0.1/' -e 's/^seeds = .*/seeds = [1]/' \
    -e '0,/^h = .*/s//h = [12]/' "$SPEC" > "$warm"
  [ "$DEVICE" = cpu ] && sed -i 's/^h = \[12\]/h = [8]/' "$warm"
  start_cluster 1 warm
  w1=$(study "$warm" "$WORK/warm") || { stop_cluster; return 1; }
  stop_cluster
  say "scale: warm-up (kernel cache: one short batch on 1 worker) $w1 s"
  start_cluster 1 one
  w1=$(study "$SPEC" "$WORK/one") || { stop_cluster; return 1; }
  stop_cluster
  say "scale: $SPEC on 1 worker: $w1 s"
  if ((WORKERS < 2)); then say "scale: one worker only on this host: no N-worker sweep"; return 0; fi
  start_cluster "$WORKERS" many
  wn=$(study "$SPEC" "$WORK/many") || { stop_cluster; return 1; }
  stop_cluster
  echo "$wn" > "$WORK/many.wall"
  say "scale: $SPEC on $WORKERS workers: $wn s"
  "$PY" benchmarks/dask_check.py compare "$WORK/one" "$WORK/many" --workers "$WORKERS" --wall-ref "$w1" \
    --wall-other "$wn" --json "$OUT/compare.json" | tee -a "$LOG"
}

part_kill() {
  [ -f "$WORK/one/sweep.json" ] || { say "kill: no 1-worker sweep in $WORK/one: run the part scale first"; return 1; }
  ((WORKERS >= 2)) || { say "kill: needs 2 workers or more"; return 1; }
  local wn need
  wn=$(cat "$WORK/many.wall" 2>/dev/null || echo 0)
  need=$(python3 -c "print(int(2 * float('$wn')) + 30)")
  if (($(left) < need)); then
    say "kill: skipped (budget: $(left) s left, ~$need s needed): bash benchmarks/dask_gpu.sh $need kill"; return 0
  fi
  start_cluster "$WORKERS" kill
  rm -rf "$WORK/kill"
  local t0 t1 rc
  t0=$(date +%s.%N)
  timeout "$(($(left) - 10))" "$PY" -m warpgran.cli study "$SPEC" --device "$DEV" --dask "$ADDR" --out "$WORK/kill" \
    --no-analysis --quiet > "$WORK/kill.log" 2>&1 &
  local spid=$!
  "$PY" benchmarks/dask_check.py kill "$ADDR" "$WORK/kill" --record "$WORK/kill.record.json" \
    --timeout "$(($(left) - 20))" | tee -a "$LOG"
  wait $spid; rc=$?
  t1=$(date +%s.%N)
  stop_cluster
  say "kill: the sweep with one worker killed: exit status $rc, $(python3 -c "print(f'{$t1 - $t0:.2f}')") s"
  "$PY" benchmarks/dask_check.py killed "$WORK/kill" --record "$WORK/kill.record.json" --ref "$WORK/one" \
    --json "$OUT/killed.json" | tee -a "$LOG"
}

if [ "${1:-}" = stash ]; then stash; exit 0; fi
BUDGET=${1:-570}; shift || true
(($#)) || set -- scale kill
: > "$LOG"
say "dask_gpu: $(date -u +%FT%TZ), host $(hostname), commit $(git rev-parse --short HEAD 2>/dev/null || echo '?')," \
    "device $DEVICE, $WORKERS worker(s), spec $SPEC, budget $BUDGET s"
if [ "$DEVICE" = cpu ]; then
  say "dask_gpu: CPU $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores," \
      "load $(cut -d' ' -f1-3 /proc/loadavg)"
else
  nvidia-smi --query-gpu=index,name,driver_version,memory.total --format=csv,noheader | tee -a "$LOG"
fi
setup
status=0
for p in "$@"; do
  case $p in
    scale) part_scale || status=1 ;;
    kill) part_kill || status=1 ;;
    *) say "unknown part $p"; status=2 ;;
  esac
done
say "dask_gpu: done, exit status $status, $(( $(date +%s) - budget_start )) s"
exit $status
