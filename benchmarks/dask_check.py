"""The checks of benchmarks/dask_gpu.sh (a sweep through Dask on 1 and on N workers, and with a worker killed).

Usage::

    python benchmarks/dask_check.py wait ADDRESS N [--timeout S]        # until N workers have joined
    python benchmarks/dask_check.py compare REF OTHER --workers N --wall-ref S --wall-other S [--json F]
    python benchmarks/dask_check.py kill ADDRESS STUDY --record F [--timeout S]
    python benchmarks/dask_check.py killed STUDY --record F --ref REF [--json F]

``compare``: every run of the study folder OTHER (a sweep on N workers) against the same run in REF (the same
spec on one worker): vbar.npz (times, vbar) the same bits, and the run's row of ``warpgran.studies.t1_analysis``
(``analyse_run``: T1 measured with v_inf free when steady, beta, s, h, T1 of Eq. 13, ...) the same but for the
wall time; then the speed-up wall_ref / wall_other and its ideal for these batches: the sum of REF's batch
times over the longest-first greedy schedule of them on N workers (what Dask does with tasks submitted longest
first), so that a sweep which cannot fill N workers is not read as a slow executor. Exit 1 if a run differs.

``kill``: watches the study folder STUDY of a sweep running on the scheduler at ADDRESS; once a worker that has
finished a batch is running another, kills its process (SIGKILL; same host) and writes to ``--record`` the
worker, its pid, the batches it held (running or waiting there) and the summaries written so far.

``killed`` (after the sweep): every run done; every run finished before the kill keeps its summary (the same
bytes: not run again); the batches the killed worker held finished on other workers; every run's vbar the same
bits as in REF (a batch run again from its start, or from a checkpoint, gives the same trajectory). Exit 1 if not.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from warpgran.studies import sweep  # noqa: E402

# row keys that differ between two executions of the same run (warpgran.studies.t1_analysis.analyse_run)
VOLATILE = ("wall_s",)


def runs(study) -> dict[str, Path]:
    """run_id -> run folder, for every run of the study folder's index (sweep.json)."""
    index = json.loads((Path(study) / "sweep.json").read_text())
    return {r["run_id"]: Path(study) / r["run_dir"] for r in index["runs"]}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def vbar_same_bits(rd_a, rd_b) -> bool:
    with np.load(Path(rd_a) / "vbar.npz") as za, np.load(Path(rd_b) / "vbar.npz") as zb:
        return all(same_bits(za[k], zb[k]) for k in ("times", "vbar"))


def greedy_makespan(times: list[float], n: int) -> float:
    """The wall time of jobs of the given durations [s] run longest first, each on the first free of n workers."""
    free = [0.0] * max(1, n)
    for t in sorted(times, reverse=True):
        k = free.index(min(free))
        free[k] += t
    return max(free)


def batch_times(study) -> list[float]:
    """Wall time [s] of each batch of a study folder (its runs' summaries: batch.index, batch.wall_s)."""
    seen = {}
    for rd in runs(study).values():
        s = sweep.read_summary(rd) or {}
        b = s.get("batch") or {}
        if "index" in b and b.get("wall_s") is not None:
            seen[b["index"]] = float(b["wall_s"])
    return list(seen.values())


def compare(ref, other, *, workers: int, wall_ref: float, wall_other: float) -> dict:
    from warpgran.studies import t1_analysis

    ra, rb = runs(ref), runs(other)
    rows = []
    for rid in sorted(ra):
        row = dict(run_id=rid)
        sa, sb = sweep.read_summary(ra[rid]) or {}, sweep.read_summary(rb.get(rid, Path("/nonexistent"))) or {}
        row.update(status_ref=sa.get("status"), status_other=sb.get("status"), worker_other=sb.get("worker"))
        ok = rid in rb and sa.get("status") == sb.get("status") == "done"
        if ok:
            row["vbar_same_bits"] = vbar_same_bits(ra[rid], rb[rid])
            ta, tb = t1_analysis.analyse_run(ra[rid]), t1_analysis.analyse_run(rb[rid])
            for k in VOLATILE:
                ta.pop(k, None), tb.pop(k, None)
            row.update(t1_ref=ta.get("t1_measured"), t1_other=tb.get("t1_measured"), steady=ta.get("steady"),
                       analysis_same=json.dumps(ta, sort_keys=True, default=str)
                       == json.dumps(tb, sort_keys=True, default=str), message=ta.get("message", ""))
            ok = row["vbar_same_bits"] and row["analysis_same"]
        row["same"] = bool(ok)
        rows.append(row)
    bt = batch_times(ref)
    ideal = sum(bt) / greedy_makespan(bt, workers) if bt else None
    speedup = wall_ref / wall_other
    return dict(workers=workers, wall_ref_s=wall_ref, wall_other_s=wall_other, speedup=speedup,
                efficiency=speedup / workers, ideal_speedup=ideal, batch_wall_s=sorted(bt, reverse=True),
                n_runs=len(rows), n_same=sum(r["same"] for r in rows), rows=rows)


def print_compare(res: dict) -> None:
    for r in res["rows"]:
        t1 = "not steady" if not r.get("steady") else f"T1 {r['t1_ref']:.6g} s / {r['t1_other']:.6g} s"
        print(f"  {r['run_id']}: {'same' if r['same'] else 'DIFFERENT'} (vbar bits {r.get('vbar_same_bits')}, "
              f"analysis row {r.get('analysis_same')}; {t1}; on {r.get('worker_other')})")
    ideal = res["ideal_speedup"]
    print(f"dask_check: 1 worker {res['wall_ref_s']:.1f} s, {res['workers']} workers {res['wall_other_s']:.1f} s: "
          f"speed-up {res['speedup']:.2f} ({res['efficiency']:.2f} x N); these batches allow at most "
          + (f"{ideal:.2f}" if ideal else "?")
          + f" (batch times {', '.join(f'{t:.1f}' for t in res['batch_wall_s'])} s)")
    print(f"dask_check: {res['n_same']}/{res['n_runs']} runs the same bits (vbar) and the same T1 analysis")


def wait_workers(address: str, n: int, timeout: float) -> None:
    from distributed import Client

    with Client(address, timeout=timeout) as c:
        c.wait_for_workers(n, timeout=timeout)
        print(f"dask_check: {len(c.scheduler_info()['workers'])} worker(s) on {address}")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def kill(address: str, study, *, record, timeout: float) -> dict:
    """Kill (SIGKILL) a worker that has finished a batch, while it runs another (module docstring)."""
    from distributed import Client

    study = Path(study)
    deadline = time.monotonic() + timeout
    with Client(address, timeout=60) as c:
        while time.monotonic() < deadline:
            time.sleep(0.2)
            try:
                rs = runs(study)
            except (OSError, ValueError):
                continue  # the sweep has not written its index yet
            done = {rid: sweep.read_summary(rd) for rid, rd in rs.items()}
            done = {rid: s for rid, s in done.items() if s and s.get("status") == "done"}
            busy = {w: ks for w, ks in c.processing().items() if ks}
            cands = [w for w in busy if w in {s.get("worker") for s in done.values()}]
            if not cands:
                continue
            w = cands[0]
            pid = c.run(os.getpid, workers=[w])[w]
            try:
                running = c.run(lambda dask_worker: sorted(str(t.key) for t in dask_worker.state.executing),
                                workers=[w])[w]
            except Exception:  # noqa: BLE001 - the worker's internals: informative only
                running = None
            held = sorted(busy[w])
            before = {rid: _digest(rs[rid] / sweep.SUMMARY) for rid in done}
            os.kill(pid, signal.SIGKILL)
            batches = {int(m.group(1)) for k in held if (m := re.match(r"warpgran-batch-(\d+)-", k))}
            rec = dict(worker=w, pid=pid, killed_at=time.time(), held=held, running=running,
                       held_batches=sorted(batches), done_before=before)
            Path(record).write_text(json.dumps(rec, indent=1))
            print(f"dask_check: killed worker {w} (pid {pid}) holding batch(es) {rec['held_batches']} "
                  f"(running: {running}); {len(before)} run(s) finished before")
            return rec
    raise SystemExit(f"dask_check: no worker had finished a batch and started another within {timeout} s")


def killed(study, *, record, ref) -> dict:
    rec = json.loads(Path(record).read_text())
    rs, rr = runs(study), runs(ref)
    problems = []
    summaries = {rid: sweep.read_summary(rd) or {} for rid, rd in rs.items()}
    for rid, s in summaries.items():
        if s.get("status") != "done":
            problems.append(f"{rid}: {s.get('status', 'pending')}")
    for rid, digest in rec["done_before"].items():
        if _digest(rs[rid] / sweep.SUMMARY) != digest:
            problems.append(f"{rid}: finished before the kill, run again")
    # written after the kill (a summary written in the instant between the last look and the kill is not)
    after = {rid for rid in summaries if rid not in rec["done_before"]
             and (rs[rid] / sweep.SUMMARY).exists()
             and (rs[rid] / sweep.SUMMARY).stat().st_mtime > rec["killed_at"]}
    lost = sorted(rid for rid in after if (summaries[rid].get("batch") or {}).get("index") in rec["held_batches"])
    for rid in sorted(after):
        if summaries[rid].get("worker") == rec["worker"]:
            problems.append(f"{rid}: finished after the kill, on the killed worker")
    bits = {rid: vbar_same_bits(rs[rid], rr[rid]) for rid in rs if summaries[rid].get("status") == "done"}
    problems += [f"{rid}: vbar differs from the 1-worker sweep" for rid, same in bits.items() if not same]
    res = dict(worker=rec["worker"], held_batches=rec["held_batches"], lost_runs=sorted(lost),
               finished_before=sorted(rec["done_before"]), n_runs=len(rs),
               n_done=sum(s.get("status") == "done" for s in summaries.values()),
               rerun_on={rid: summaries[rid].get("worker") for rid in lost}, vbar_same_bits=all(bits.values()),
               problems=problems)
    print(f"dask_check: worker {rec['worker']} killed holding batch(es) {rec['held_batches']}: "
          f"{res['n_done']}/{res['n_runs']} runs done; {len(rec['done_before'])} finished before the kill, "
          f"kept; lost batch rerun on {sorted(set(res['rerun_on'].values()))}; vbar as on 1 worker: "
          f"{res['vbar_same_bits']}")
    for p in problems:
        print(f"dask_check: PROBLEM {p}")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="dask_check.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("wait")
    w.add_argument("address")
    w.add_argument("n", type=int)
    w.add_argument("--timeout", type=float, default=180.0)
    c = sub.add_parser("compare")
    c.add_argument("ref")
    c.add_argument("other")
    c.add_argument("--workers", type=int, required=True)
    c.add_argument("--wall-ref", type=float, required=True)
    c.add_argument("--wall-other", type=float, required=True)
    c.add_argument("--json")
    k = sub.add_parser("kill")
    k.add_argument("address")
    k.add_argument("study")
    k.add_argument("--record", required=True)
    k.add_argument("--timeout", type=float, default=300.0)
    kd = sub.add_parser("killed")
    kd.add_argument("study")
    kd.add_argument("--record", required=True)
    kd.add_argument("--ref", required=True)
    kd.add_argument("--json")
    a = p.parse_args(argv)
    if a.cmd == "wait":
        wait_workers(a.address, a.n, a.timeout)
        return 0
    if a.cmd == "compare":
        res = compare(a.ref, a.other, workers=a.workers, wall_ref=a.wall_ref, wall_other=a.wall_other)
        print_compare(res)
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1))
        return 0 if res["n_same"] == res["n_runs"] else 1
    if a.cmd == "kill":
        kill(a.address, a.study, record=a.record, timeout=a.timeout)
        return 0
    res = killed(a.study, record=a.record, ref=a.ref)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0 if not res["problems"] else 1


if __name__ == "__main__":
    sys.exit(main())
