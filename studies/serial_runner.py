"""The reference batch runner: each scene of a batch run alone, one after another, with today's single-scene
path (``chute.prepare`` -> ``chute.from_prepared`` -> samples of ``chute.mean_velocity`` and
``measure.SlabProfiler``), honouring the contract of ``warpgran.batch.run_batch`` (``studies/sweep.py``)::

    run_batch_serial(cases, *, device, workdir, progress=None, solver_options=None) -> list[dict]

Per case (keys in ``studies/sweep.py``), in its run_dir:

1. ``prepared.npz``: the case's scene (:func:`warpgran.studies.sweep.case_scene`) sedimented at rest
   (``chute.prepare``; skipped when the file exists, written under another name and renamed when complete).
2. The flow from rest on the constant slope for ``duration`` s: every ``every`` s (rounded to whole chunks of
   ``time.check_every`` steps, ``chute._steps``; sample 0 at t = 0) the depth-averaged velocity
   vbar = sum(m v_x) / sum(m) [m/s] of the mobile grains and a depth profile (``SlabProfiler``, bins 1 d).
3. Every ``checkpoint_wall_s`` of wall time: ``flow.ckpt.h5`` (``warpgran.checkpoint``, complete state) with
   the record so far (``profiles.partial.h5``, ``vbar.partial.npz``); a rerun resumes from them: the
   trajectory is bit-identical on the same device, and the record continues where it stopped.
4. At the end: ``profiles.h5`` (``measure.save_profiles``), ``vbar.npz`` (times [s], vbar [m/s]) and
   ``result.json`` (the result below without the arrays); the partial files, the checkpoint and (unless
   ``keep_prepared``) the prepared state are removed. A rerun of a case whose result.json matches returns
   the stored result without running.

Result per case: {status: "done" | "failed" | "incomplete" (``wall_limit`` reached: checkpointed), message, times [s], vbar [m/s], n_grains (glued included),
steps (of the flow), wall_s [s] (prepare + flow, of this call), dt [s], h_base [m] (the profiler's base
level: mean top of the top glued layer), surface [m] (free-surface height of the last profile)}. A case that
fails (a blow-up, an overlap beyond the safety limit, a preparation that does not come to rest) gets
status "failed" with a message naming the run, and the next case runs. ``progress(done, total)``: simulated
seconds of flow, summed over the batch's cases. ``solver_options`` (a ``warpgran.solver.SolverOptions``, None: the
solver's defaults): how every simulation of the case steps (preparation, flow, resume).
"""

from __future__ import annotations

import json
import os
import time
import traceback
from pathlib import Path

import numpy as np

from warpgran.paths import jsonable, write_json

RESULT = "result.json"


def _init_warp():
    os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.expanduser("~"), ".cache", "warp-warpgran"))
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    wp.init()


def _replace_npz(path: Path, **arrays) -> None:
    """Atomically (warpgran.paths.atomic_file: a fresh temporary file renamed over path)."""
    from warpgran.paths import atomic_file

    with atomic_file(path) as fh:
        np.savez(fh, **arrays)


def _stored(case: dict, rd: Path):
    """The stored result of a finished case (same identity), with its arrays, or None."""
    from .sweep import identity

    try:
        r = json.loads((rd / RESULT).read_text())
    except (OSError, ValueError):
        return None
    if r.get("identity") != jsonable(identity(case)) or not (rd / "profiles.h5").exists():
        return None
    try:
        with np.load(rd / "vbar.npz") as z:
            r["times"], r["vbar"] = z["times"], z["vbar"]
    except (OSError, KeyError, ValueError):
        return None
    r.pop("identity")
    return r


def run_case(case: dict, *, device: str = "cpu", progress=None, checkpoint_wall_s: float = 300.0,
             keep_prepared: bool = False, deadline: float | None = None, solver_options=None) -> dict:
    """Run one case (module docstring) and return its result; raises on a failure (see run_batch_serial).
    ``deadline`` (a ``time.perf_counter()`` value): at the first sample after it, checkpoint and return
    status "incomplete". ``solver_options``: a ``warpgran.solver.SolverOptions`` (None: the defaults)."""
    _init_warp()
    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.checkpoint import read_checkpoint, resume, write_checkpoint

    from .sweep import case_scene, identity

    rd = Path(case["run_dir"])
    rd.mkdir(parents=True, exist_ok=True)
    old = _stored(case, rd)
    if old is not None:
        old["wall_s"] = 0.0
        return old
    t_start = time.perf_counter()
    scene = case_scene(case)
    d = scene.diameter
    prep = rd / "prepared.npz"
    if not prep.exists():
        tmp = rd / "prepared.tmp.npz"
        chute.prepare(scene, device=device, path=tmp, solver_options=solver_options)
        os.replace(tmp, prep)
    ckpt, part_p, part_v = rd / "flow.ckpt.h5", rd / "profiles.partial.h5", rd / "vbar.partial.npz"
    profiles, ts, vs = [], [], []
    n_bins = None
    if ckpt.exists() and part_p.exists() and part_v.exists():
        step = int(read_checkpoint(ckpt)["attrs"]["step"])
        sim = resume(ckpt, device=device, scene=scene, solver_options=solver_options)
        with np.load(part_v) as z:
            keep = z["steps"] <= step
            ts, vs = list(z["times"][keep]), list(z["vbar"][keep])
        profiles = [p for p in ms.load_profiles(part_p) if p.step <= step]
        n_bins = len(profiles[0].depth) if profiles else None
    else:
        sim = chute.from_prepared(prep, scene, device=device, solver_options=solver_options)
    pr = ms.SlabProfiler(sim, dy=d, n_bins=n_bins)
    n = chute._steps(sim, float(case["every"]))
    total = int(np.ceil(round(float(case["duration"]) / sim.model.dt) / n)) * n
    if not ts:
        ts, vs, profiles = [sim.time], [chute.mean_velocity(sim)], [pr.profile()]
    last_ck = time.perf_counter()
    while sim.step_count < total:
        chute._advance(sim, min(n, total - sim.step_count))
        ts.append(sim.time)
        vs.append(chute.mean_velocity(sim))
        profiles.append(pr.profile())
        if progress is not None:
            progress(sim.time)
        late = deadline is not None and time.perf_counter() >= deadline
        if (late or (checkpoint_wall_s is not None and time.perf_counter() - last_ck >= checkpoint_wall_s)) \
                and sim.step_count < total:
            tmp = rd / "profiles.partial.tmp.h5"
            ms.save_profiles(tmp, profiles, profiler=pr, sim=sim)
            os.replace(tmp, part_p)
            _replace_npz(part_v, times=np.array(ts), vbar=np.array(vs), steps=np.array([p.step for p in profiles]))
            write_checkpoint(ckpt, sim)
            last_ck = time.perf_counter()
            if late:
                return dict(status="incomplete", message=f"wall limit reached at t = {sim.time:.4g} s of "
                            f"{float(case['duration']):.4g} s; checkpointed, a rerun continues",
                            times=np.array(ts), vbar=np.array(vs), n_grains=int(sim.model.n),
                            steps=int(sim.step_count), wall_s=time.perf_counter() - t_start, dt=float(sim.model.dt),
                            h_base=float(pr.base_level), surface=float(profiles[-1].surface))
    times, vbar = np.array(ts), np.array(vs)
    tmp = rd / "profiles.tmp.h5"
    ms.save_profiles(tmp, profiles, profiler=pr, sim=sim)
    os.replace(tmp, rd / "profiles.h5")
    _replace_npz(rd / "vbar.npz", times=times, vbar=vbar)
    result = dict(status="done", message="", n_grains=int(sim.model.n), steps=int(sim.step_count),
                  wall_s=time.perf_counter() - t_start, dt=float(sim.model.dt), h_base=float(pr.base_level),
                  surface=float(profiles[-1].surface))

    write_json(rd / RESULT, {**result, "identity": identity(case)})
    for p in (part_p, part_v, ckpt) + (() if keep_prepared else (prep,)):
        p.unlink(missing_ok=True)
    return {**result, "times": times, "vbar": vbar}


def run_batch_serial(cases: list[dict], *, device: str, workdir, progress=None, checkpoint_wall_s: float = 300.0,
                     keep_prepared: bool = False, wall_limit: float | None = None, solver_options=None) -> list[dict]:
    """Run each case alone, in order (module docstring); one result per case. ``wall_limit`` [s]: past it, the
    running case is checkpointed and it and those not started are returned "incomplete" (the first case of a
    call always starts: every call advances)."""
    total = float(sum(float(c["duration"]) for c in cases))
    deadline = None if wall_limit is None else time.perf_counter() + float(wall_limit)
    results = []
    before = 0.0
    for c in cases:
        if deadline is not None and time.perf_counter() >= deadline and results:  # the first one always starts
            results.append(dict(status="incomplete", message="wall limit reached before this run started"))
            continue
        cb = (lambda t, b=before: progress(b + t, total)) if progress is not None else None
        try:
            r = run_case(c, device=device, progress=cb, checkpoint_wall_s=checkpoint_wall_s,
                         keep_prepared=keep_prepared, deadline=deadline, solver_options=solver_options)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as e:  # noqa: BLE001 - reported per case, the batch goes on
            r = dict(status="failed", message=f"{c.get('run_id', c['run_dir'])}: {type(e).__name__}: {e}",
                     traceback=traceback.format_exc())
        results.append(r)
        before += float(c["duration"])
        if progress is not None:
            progress(before, total)
    return results
