"""A sweep of chute flows from a TOML spec, in batches, resumable: ``warpgran study SPEC.toml``.

Usage::

    warpgran study SPEC.toml [--device cpu|cuda:0] [--dask local|tcp://HOST:PORT] [--workers N] [--out DIR]
                             [--max-grains N] [--max-scenes N] [--runner auto|serial|batch] [--dry-run]
                             [--no-analysis | --analysis-only] [--quiet]
                             [--scheme S] [--cell-list | --no-cell-list] [--no-graph]

SPEC is a TOML file or the name of a packaged spec (``tiny_cpu``, ``paper_fig6``, ...: ``studies/specs/``, installed
as ``warpgran/studies/specs/``). The solver's options (``--scheme``, ``--cell-list``, ``--no-graph``, and the
environment variables of ``warpgran run``: ``warpgran.cli_common.solver_options``) are passed to every batch, as
``solver_options=`` a ``warpgran.solver.SolverOptions``; they change how a step is computed, not the runs (a
finished run is not run again under other options).

Spec (TOML; examples in ``studies/specs/``; every key is checked, an unknown one is an error)::

    [study]
    name = "paper_fig6"
    scene = "paper_fig4_accel"   # base scene: a name in warpgran/scenes, or a TOML path relative to the spec
    precision = "mixed"          # scene.precision of every run
    youngs_modulus = 1.31e10     # [Pa]; omitted: the base scene's
    duration = 5.0               # run length [T1 of Eq. (13) with the paper's rheology, see below]
    every = 0.02                 # sampling of v(t) and of the profiles [same unit]
    seeds = [1, 2, 3]
    box_length = 96.0            # periodic length [d]; omitted: the base scene's
    # t1_beta = 1.35, t1_s = 0.80   the rheology of the nominal T1 (default: the paper's)

    [batch]                      # optional
    max_grains = 1000000         # grains per batch (default 1e6 on CUDA, 5e4 on the CPU)
    max_scenes = 256             # scenes per batch

    [analysis]                   # optional: options of warpgran.studies.t1_analysis (its DEFAULTS)

    [[sets]]                     # one or more: each is the product h x d x theta x seeds
    group = "variable h"         # the legend entry of Fig. 6
    h = [12, 16, 24]             # layer thickness packing.height [d]
    d = [0.1]                    # grain diameter [m]
    theta = [17]                 # slope [deg], constant from t = 0
    # friction = [0.3, 0.5, 0.7]  optional: material.friction of the grains (default: the base scene's)
    # any [study] key but name (seeds, precision, youngs_modulus, duration, every, scene, box_length) overrides it

Cases. A case is one flow: the base scene with ``scene.seed``, ``grains.diameter = d``, ``packing.height = h``,
``gravity.theta = theta`` (constant schedule), ``scene.precision``, ``material.youngs_modulus`` and
``box.length``, sedimented at rest and then released on the slope at t = 0. Its duration and sampling are
given in units of its nominal T1: Eq. (13) (``warpgran.theory.t1``) for h = packing.height d, the case's d
and theta, and the paper's rheology (beta = 1.35, Fig. 3b; s = 0.80, Fig. 2). A case that appears in
several sets is run once (its ``groups`` lists them all). Case dict (what a runner receives): h [d],
d [m], theta [deg], seed, youngs_modulus [Pa] (None = the scene's), precision, duration [s], every [s],
run_dir (Path), and scene (base scene path), box_length [d] (None = the scene's), run_id, groups,
t1_nominal [s], duration_t1 (a runner may ignore the last four).

A set's optional ``friction`` list is one more dimension of its product (``material.friction``; the case's
``friction`` key, None = the scene's; run ids then end in ``_mu<value>``).

Batches. Cases are grouped by what one batch must share (``warpgran.batch.batch_key`` of their scenes: one
time step dt = dt_factor d sqrt(rho/E), kernels, box; friction and other per-scene material may differ), sorted by duration (longest first, so a batch
holds runs of similar length) and packed first-fit into batches of at most ``max_grains`` grains (estimated:
mobile grains of the packing plus the base) and ``max_scenes`` scenes. One batch is one call of the runner::

    run_batch(cases, *, device, workdir, progress=None, solver_options=None) -> list[dict]   # per case, in order

returning per case {status: "done" | "failed" | "incomplete" (a ``wall_limit`` [s] keyword, if the runner takes
one, was reached: a rerun continues), message, times [s], vbar [m/s], n_grains, steps, wall_s [s],
dt [s], h_base [m] (top of the glued base), surface [m]}, having written into the case's run_dir the
profiles (``profiles.h5``, warpgran.measure layout), ``vbar.npz`` (times, vbar) and its checkpoints.
``progress(done, total)`` (any unit, e.g. simulated seconds or steps) reports its advance; ``solver_options``
(a ``warpgran.solver.SolverOptions``, None: the solver's defaults) is given only when the sweep has some, to a
runner that must take it (an error before anything runs otherwise). The runner is
``warpgran.batch.run_batch`` when that module exists (all scenes of a batch in one model), else
:func:`warpgran.studies.serial_runner.run_batch_serial` (each alone, the reference).

Results and resume. :func:`execute_batch` (wherever the batch runs) writes ``summary.json`` into each run_dir
(the case, the runner's result without the arrays, the device, the solver's options, the batch, the Dask worker's
address or None, the time); ``vbar.npz`` too when the runner did not; runs of the batch already done are not run again. A run
whose summary says "done" for the same case (same identity keys) is finished: a rerun of the sweep skips it,
and an interrupted sweep continues with the others (the runner resumes an interrupted run from its own
checkpoints). Failed runs are run again. ``OUT/sweep.json`` indexes the runs (rewritten after every batch).
Layout::

    OUT/spec.toml               the spec as given
    OUT/sweep.json              {name, spec, device, runs: [{run_id, status, message, run_dir, groups}]}
    OUT/runs/<run_id>/          summary.json, vbar.npz, profiles.h5 (+ the runner's checkpoints)
    OUT/t1_study.json, .md, fig6.png    the analysis (warpgran.studies.t1_analysis)

Executors. Local (default): batches one after another in this process, no server. Dask (``client=`` a
``distributed.Client``; the command's ``--dask local`` starts a ``LocalCluster`` of ``--workers`` workers,
``--dask tcp://HOST:PORT`` joins a running scheduler): one task per batch. With a CUDA device tasks ask for the
resource ``GPU = 1``: workers must declare it (``dask worker ADDRESS --resources GPU=1``, one per GPU, with
CUDA_VISIBLE_DEVICES set so that each sees its own card as cuda:0); ``--dask local`` on CUDA starts one worker
per card, declares the resource and gives worker k the card cuda:k. Run directories must be on a file system
that the workers and this process share. A worker lost in the middle of a sweep (its process killed, its
machine gone) costs only the batch it was running: the scheduler gives that task to another worker (Dask's own
rescheduling of a lost worker's tasks, up to ``distributed.scheduler.allowed-failures`` times; no ``retries=``,
which concerns a task that raises, and a runner that raises gives failed runs instead); finished tasks are
released at once, so that their results are not computed again, and a task run again skips the runs already
done (``tests/test_sweep_dask.py`` kills a worker process). Progress: the local executor reports each batch's
advance (the command draws a bar per batch: tqdm when installed, else a line on stderr); the Dask one only the
start and end of batches.

Exit status of the command (``STUDY_EXIT_CODES``, in ``warpgran study --help`` and the README table): 0 every
run done, 1 some run failed (or the analysis found nothing to analyse), 2 invalid spec or arguments, or a batch
checkpoint or prepared state that cannot be used (``warpgran.checkpoint.CheckpointError``: corrupt, truncated,
another batch's, an older format; the message names the file), 3 runs left incomplete or pending by
``--wall-limit`` (run the same command again to continue; also when nothing is finished to analyse yet), 4
another warpgran study writes the same OUT (its pid is named; the lock file is ``OUT/study.lock``), 130
interrupted (finished runs are kept; run it again to continue). Every message is one line on stderr starting
with ``warpgran: study:``. The JSON files are
written atomically (a fresh temporary file renamed over them: :func:`warpgran.paths.atomic_file`).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib
import importlib.util
import itertools
import json
import logging
import math
import os
import socket
import sys
import time
import tomllib
from pathlib import Path

from warpgran.paths import jsonable, write_json

log = logging.getLogger(__name__)  # warpgran.studies.sweep

SUMMARY = "summary.json"
SUMMARY_FORMAT = "warpgran-sweep-run/1"
SCENES = Path(importlib.util.find_spec("warpgran").origin).parent / "scenes"  # the packaged scenes
SPECS = Path(__file__).resolve().parent / "specs"  # the packaged specs (studies/specs, warpgran/studies/specs)

# The paper's rheology for the nominal T1 (Parez et al. 2016): beta = 1.35 +- 0.08 (Fig. 3b), s = 0.80
# (Fig. 2), theta_r = 14 deg (Sec. III; Eq. (13) does not depend on it).
PAPER_RHEOLOGY = dict(beta=1.35, s=0.80, theta_r=14.0)

PRECISIONS = ("mixed", "float64", "float32")
# keys of [study] (and, but name, of each [[sets]] entry): (type check, expected, default)
_NUMBER = (int, float)
STUDY_KEYS = {
    "name": (lambda v: isinstance(v, str) and v != "", "a non-empty string", None),
    "scene": (lambda v: isinstance(v, str) and v != "", "a scene name or TOML path", "paper_fig4_accel"),
    "precision": (lambda v: v in PRECISIONS, "one of " + ", ".join(PRECISIONS), "mixed"),
    "youngs_modulus": (lambda v: _num(v) and v > 0, "a number > 0 [Pa]", None),
    "duration": (lambda v: _num(v) and v > 0, "a number > 0 [T1]", 5.0),
    "every": (lambda v: _num(v) and v > 0, "a number > 0 [T1]", 0.02),
    "seeds": (lambda v: isinstance(v, list) and v != [] and all(isinstance(s, int) and not isinstance(s, bool)
                                                              and s >= 0 for s in v),
              "a non-empty list of integers >= 0", [1]),
    "box_length": (lambda v: _num(v) and v >= 1, "a number >= 1 [d]", None),
    "t1_beta": (lambda v: _num(v) and v > 0, "a number > 0", PAPER_RHEOLOGY["beta"]),
    "t1_s": (lambda v: _num(v) and 0 < v < 1, "a number in (0, 1)", PAPER_RHEOLOGY["s"]),
}
SET_KEYS = {
    "group": (lambda v: isinstance(v, str), "a string", None),
    "h": (lambda v: _nums(v, lambda x: x > 0), "a non-empty list of numbers > 0 [d]", None),
    "d": (lambda v: _nums(v, lambda x: x > 0), "a non-empty list of numbers > 0 [m]", None),
    "theta": (lambda v: _nums(v, lambda x: 0 < x < 90), "a non-empty list of numbers in (0, 90) [deg]", None),
    "friction": (lambda v: _nums(v, lambda x: 0 < x <= 10), "a non-empty list of numbers in (0, 10]", None),
}
BATCH_KEYS = {
    "max_grains": (lambda v: isinstance(v, int) and v > 0, "an integer > 0", None),
    "max_scenes": (lambda v: isinstance(v, int) and v > 0, "an integer > 0", 256),
}
DEFAULT_MAX_GRAINS = {"cuda": 1_000_000, "cpu": 50_000}
# the keys that make a run the same run (a finished run is skipped only if they all match)
IDENTITY = ("h", "d", "theta", "seed", "youngs_modulus", "precision", "duration", "every", "scene", "box_length",
            "friction")
# identity keys added after runs were written: part of a run's identity only where the case sets them, so that the
# summaries written before them still identify their runs
OPTIONAL_IDENTITY = ("friction",)


def _num(v) -> bool:
    return isinstance(v, _NUMBER) and not isinstance(v, bool) and math.isfinite(v)


def _nums(v, ok) -> bool:
    return isinstance(v, list) and v != [] and all(_num(x) and ok(x) for x in v)


class SpecError(ValueError):
    """An invalid sweep spec; the message names the file, the key and what is expected."""


@dataclasses.dataclass
class Spec:
    """A validated sweep spec (module docstring). ``study``: the [study] values with defaults; ``sets``: the
    [[sets]] entries, each complete (study defaults filled in); ``batch``, ``analysis``: those tables."""

    path: Path | None
    name: str
    study: dict
    sets: list
    batch: dict
    analysis: dict
    text: str = ""


def _check(table: dict, keys: dict, where: str, path) -> None:
    for k, v in table.items():
        if k not in keys:
            raise SpecError(f"{path}: {where}.{k}: unknown key; {where} has " + ", ".join(keys))
        ok, expected, _ = keys[k]
        if not ok(v):
            raise SpecError(f"{path}: {where}.{k} = {v!r}: expected {expected}")


def spec_from_dict(data: dict, *, base_dir: Path | None = None, path="<spec>", text: str = "") -> Spec:
    """Validate a spec dict (as read from TOML) into a :class:`Spec`; raises SpecError naming the key."""
    from . import t1_analysis

    for sec in data:
        if sec not in ("study", "sets", "batch", "analysis"):
            raise SpecError(f"{path}: [{sec}]: unknown section; sections are [study], [[sets]], [batch], [analysis]")
    study = data.get("study", {})
    if not isinstance(study, dict):
        raise SpecError(f"{path}: study: a table [study] expected")
    _check(study, STUDY_KEYS, "study", path)
    if "name" not in study:
        raise SpecError(f"{path}: study.name: missing (a name for the study)")
    st = {k: study.get(k, default) for k, (_, _, default) in STUDY_KEYS.items()}
    st["scene"] = str(resolve_scene(st["scene"], base_dir, path))
    sets = data.get("sets")
    if not isinstance(sets, list) or not sets or not all(isinstance(s, dict) for s in sets):
        raise SpecError(f"{path}: sets: one or more [[sets]] tables expected (with h, d, theta)")
    out_sets = []
    set_keys = {**SET_KEYS, **{k: v for k, v in STUDY_KEYS.items() if k != "name"}}
    for i, s in enumerate(sets):
        where = f"sets[{i}]"
        _check(s, set_keys, where, path)
        for k in ("h", "d", "theta"):
            if k not in s:
                raise SpecError(f"{path}: {where}.{k}: missing (a list of values)")
        full = {**st, **s}
        full.pop("name")
        full["group"] = s.get("group") or f"set {i + 1}"
        if "scene" in s:
            full["scene"] = str(resolve_scene(s["scene"], base_dir, path))
        if full["every"] >= full["duration"]:
            raise SpecError(f"{path}: {where}.every = {full['every']!r}: must be less than duration "
                            f"({full['duration']!r}) [T1]")
        out_sets.append(full)
    batch = data.get("batch", {})
    if not isinstance(batch, dict):
        raise SpecError(f"{path}: batch: a table [batch] expected")
    _check(batch, BATCH_KEYS, "batch", path)
    analysis = data.get("analysis", {})
    if not isinstance(analysis, dict):
        raise SpecError(f"{path}: analysis: a table [analysis] expected")
    try:
        analysis = t1_analysis.check_options(analysis)
    except ValueError as e:
        raise SpecError(f"{path}: analysis.{e}") from None
    return Spec(path=Path(path) if path != "<spec>" else None, name=st["name"], study=st, sets=out_sets,
                batch={k: batch.get(k, d) for k, (_, _, d) in BATCH_KEYS.items()}, analysis=analysis, text=text)


def packaged_specs() -> list[str]:
    """The names of the packaged specs (``SPECS``)."""
    return sorted(p.stem for p in SPECS.glob("*.toml"))


def resolve_spec(name) -> Path:
    """A spec path: the file if it exists, else a packaged spec of that name (``tiny_cpu`` or ``tiny_cpu.toml`` ->
    ``SPECS/tiny_cpu.toml``); SpecError naming the packaged ones if neither."""
    from warpgran.paths import packaged_file

    p = packaged_file(name, SPECS)
    if p is not None:
        return p
    raise SpecError(f"{name}: no such spec file, nor a packaged spec (one of {', '.join(packaged_specs())})")


def load_spec(path) -> Spec:
    """Read and validate a spec TOML file, or a packaged spec by name (:func:`resolve_spec`; module docstring)."""
    path = resolve_spec(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except OSError as e:
        raise SpecError(f"{path}: not readable ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: not valid TOML ({e})") from None
    return spec_from_dict(data, base_dir=path.resolve().parent, path=str(path), text=text)


def resolve_scene(name: str, base_dir: Path | None, path="<spec>") -> Path:
    """A scene given by name (``warpgran/scenes/NAME.toml``) or by a path (relative to the spec's folder)."""
    cands = []
    p = Path(name)
    if p.suffix == ".toml":
        cands += [p] if p.is_absolute() else [(base_dir or Path.cwd()) / p, Path.cwd() / p]
    else:
        cands.append(SCENES / f"{name}.toml")
    for c in cands:
        if c.exists():
            return c.resolve()
    known = ", ".join(sorted(x.stem for x in SCENES.glob("*.toml")))
    raise SpecError(f"{path}: scene = {name!r}: no such scene (a TOML path relative to the spec, or one of {known})")


# ----------------------------------------------------------------------------- cases


def case_scene(case: dict):
    """The scene of a case (``warpgran.batch.case_scene``): its base scene with the case's seed, d, h, theta
    (constant), precision, E and periodic length."""
    from warpgran.batch import case_scene as scene_of

    return scene_of(case)


def nominal_t1(h: float, d: float, theta: float, *, beta: float = PAPER_RHEOLOGY["beta"],
               s: float = PAPER_RHEOLOGY["s"], rho: float = 2500.0, g: float = 9.81) -> float:
    """T1 [s] of Eq. (13) (``warpgran.theory.t1``) for h [d], d [m], theta [deg] and the given rheology."""
    from warpgran.theory import FlowParams, t1

    return t1(FlowParams.from_degrees(h=h * d, d=d, theta=theta, theta_r=min(PAPER_RHEOLOGY["theta_r"], theta / 2),
                                      beta=beta, s=s, rho=rho, g=g))


def run_id(case: dict) -> str:
    """A readable, unique directory name for a case."""
    E = "Escene" if case.get("youngs_modulus") is None else f"E{case['youngs_modulus']:.3g}"
    L = "" if case.get("box_length") is None else f"_L{case['box_length']:g}"
    base = Path(case["scene"]).stem
    mu = "" if case.get("friction") is None else f"_mu{case['friction']:g}"
    return (f"{base}_h{case['h']:g}_d{case['d']:g}_th{case['theta']:g}_{E}_{case['precision']}{L}"
            f"_T{case['duration_t1']:g}_s{case['seed']}{mu}").replace("+", "")


def expand(spec: Spec, out) -> list[dict]:
    """The spec's cases (module docstring), each once, in spec order, with run_dir under ``out/runs``."""
    from warpgran import scene as sc

    out = Path(out)
    cases: dict[str, dict] = {}
    for st in spec.sets:
        base = sc.load(st["scene"])
        rho, g = float(base.grains.density), float(base.gravity.g)
        for h, d, th, seed, mu in itertools.product(st["h"], st["d"], st["theta"], st["seeds"],
                                                    st.get("friction") or [None]):
            T1 = nominal_t1(h, d, th, beta=st["t1_beta"], s=st["t1_s"], rho=rho, g=g)
            c = dict(h=float(h), d=float(d), theta=float(th), seed=int(seed),
                     youngs_modulus=None if st["youngs_modulus"] is None else float(st["youngs_modulus"]),
                     precision=st["precision"], duration=st["duration"] * T1, every=st["every"] * T1,
                     scene=st["scene"], box_length=None if st["box_length"] is None else float(st["box_length"]),
                     duration_t1=float(st["duration"]), t1_nominal=T1)
            if mu is not None:
                c["friction"] = float(mu)  # material.friction of its scene (warpgran.batch.case_scene)
            rid = run_id(c)
            if rid in cases:
                if st["group"] not in cases[rid]["groups"]:
                    cases[rid]["groups"].append(st["group"])
                continue
            c.update(run_id=rid, groups=[st["group"]], run_dir=out / "runs" / rid)
            cases[rid] = c
    return list(cases.values())


def identity(case: dict) -> dict:
    """The keys that make two cases the same run (for resume); those of ``OPTIONAL_IDENTITY`` only where set."""
    return {k: case.get(k) for k in IDENTITY if k not in OPTIONAL_IDENTITY or case.get(k) is not None}


def estimate_grains(case: dict) -> int:
    """Grains of a case's scene: mobile grains of the packing plus the glued base (an estimate for packing)."""
    from warpgran.build import mobile_count

    s = case_scene(case)
    base = int(math.ceil(s.box.length / s.base.spacing)) * int(s.base.layers)
    if s.dim == 3:
        base *= int(math.ceil(s.box.width / s.base.spacing))
    return int(mobile_count(s)) + base


def batch_key(case: dict) -> tuple:
    """What the scenes of one batch must share: the engine's ``warpgran.batch.batch_key`` of the case's scene (one
    time step, one set of kernels and contact coefficients, one box), so that cases from different scene files
    that differ only per scene (base, packing, seed, slope) share a batch."""
    from warpgran.batch import batch_key as engine_key

    return engine_key(case_scene(case))


def pack(cases: list[dict], *, max_grains: int, max_scenes: int = 256, grains=None) -> list[list[dict]]:
    """Batches of compatible cases (:func:`batch_key`), longest runs first, first-fit within ``max_grains``
    grains and ``max_scenes`` scenes; a case larger than max_grains gets a batch of its own.
    ``grains(case)``: the estimate (default :func:`estimate_grains`)."""
    grains = grains or estimate_grains
    groups: dict[tuple, list] = {}
    for c in cases:
        groups.setdefault(batch_key(c), []).append(c)
    batches = []
    for key in groups:
        open_: list[list] = []  # [cases, grains]
        for c in sorted(groups[key], key=lambda c: (-c["duration"], c["run_id"])):
            n = int(grains(c))
            for b in open_:
                if b[1] + n <= max_grains and len(b[0]) < max_scenes:
                    b[0].append(c)
                    b[1] += n
                    break
            else:
                open_.append([[c], n])
        batches += [b[0] for b in open_]
    return batches


# ----------------------------------------------------------------------------- results


def read_summary(run_dir) -> dict | None:
    """The run's summary.json, or None if there is none (or it is unreadable)."""
    p = Path(run_dir) / SUMMARY
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def is_done(case: dict) -> bool:
    """True if the case's run_dir holds a finished run of the same case."""
    s = read_summary(case["run_dir"])
    return bool(s and s.get("status") == "done" and s.get("case", {}).get("identity") == jsonable(identity(case)))


_ASSIGNED_DEVICE: str | None = None  # set on a Dask worker by start_dask (worker k of a local cluster: cuda:k)


def _assign_device(device: str) -> str:
    global _ASSIGNED_DEVICE
    _ASSIGNED_DEVICE = device
    return device


def _worker_address() -> str | None:
    """The address of the Dask worker running this batch, or None outside a Dask worker (local executor)."""
    if "distributed" not in sys.modules:
        return None
    try:
        return str(sys.modules["distributed"].get_worker().address)
    except (ValueError, AttributeError):
        return None


def _device_name(device: str) -> str:
    """The card's name (Warp's), or the device string where Warp cannot say."""
    try:
        import warp as wp

        return str(wp.get_device(device).name)
    except Exception:  # noqa: BLE001 - a name only
        return str(device)


def _accepts(fn, name: str) -> bool:
    import inspect

    try:
        ps = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in ps or any(p.kind == p.VAR_KEYWORD for p in ps.values())


def batch_workdir(root, cases: list[dict]) -> Path:
    """A batch's own work folder (its checkpoints), named by the runs it holds: the same batch, rerun, finds it."""
    import hashlib

    h = hashlib.sha1("\n".join(sorted(c["run_id"] for c in cases)).encode()).hexdigest()[:12]
    return Path(root) / f"batch-{h}"


def _advance_of(progress):
    """The runner's progress callback: progress(done, total) numbers, or (tolerated) a message string or a
    batch object with ``step_count`` and ``members[].end_step``."""
    if progress is None:
        return None

    def cb(*args):
        if len(args) == 2 and all(isinstance(a, (int, float)) for a in args):
            progress(float(args[0]), float(args[1]))
        elif len(args) == 1 and isinstance(args[0], str):
            log.info("%s", args[0])
        elif len(args) == 1 and hasattr(args[0], "step_count") and hasattr(args[0], "members"):
            b = args[0]
            progress(float(b.step_count), float(max([m.end_step for m in b.members] or [1])))

    return cb


def execute_batch(runner, cases: list[dict], *, device: str, workdir, progress=None, batch: int = 0,
                  wall_limit: float | None = None, solver_options=None) -> list[dict]:
    """Run one batch with ``runner`` (module docstring) in its own folder under ``workdir`` and write each run's
    summary.json (and vbar.npz when the runner did not); returns the summaries. A runner that raises marks every
    run of the batch failed. ``wall_limit`` [s] is passed on to a runner that takes it (it then returns
    "incomplete" runs, continued by a rerun). Runs already done (:func:`is_done`) are not run again: their
    summaries are returned as they are (a Dask task run a second time, e.g. because the worker that held its
    result was lost, runs only what has not finished). ``solver_options`` (a ``warpgran.solver.SolverOptions``):
    passed on to the runner when given (it must take it: :func:`check_runner`)."""
    import numpy as np

    if _ASSIGNED_DEVICE is not None and str(device).startswith("cuda"):
        device = _ASSIGNED_DEVICE
    finished = {c["run_id"]: read_summary(c["run_dir"]) for c in cases if is_done(c)}
    if finished:
        log.info("batch %d: %d of its %d run(s) already done: not run again", batch, len(finished), len(cases))
    whole, cases = cases, [c for c in cases if c["run_id"] not in finished]
    if not cases:
        return [finished[c["run_id"]] for c in whole]
    for c in cases:
        Path(c["run_dir"]).mkdir(parents=True, exist_ok=True)
    wd = batch_workdir(workdir, cases)
    wd.mkdir(parents=True, exist_ok=True)
    kw = {"wall_limit": wall_limit} if wall_limit is not None and _accepts(runner, "wall_limit") else {}
    if solver_options is not None:
        check_runner(runner, solver_options)
        kw["solver_options"] = solver_options
    t0 = time.perf_counter()
    try:
        results = runner(cases, device=device, workdir=wd, progress=_advance_of(progress), **kw)
        if len(results) != len(cases):
            raise RuntimeError(f"runner returned {len(results)} results for {len(cases)} cases")
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as e:  # noqa: BLE001 - reported per run
        if _unusable_file(e):  # a corrupt/foreign batch checkpoint or prepared state: the command's exit 2
            raise
        log.exception("batch %d failed", batch)
        results = [dict(status="failed", message=f"batch failed: {type(e).__name__}: {e}") for _ in cases]
    wall = time.perf_counter() - t0
    name = _device_name(device)
    out = []
    for c, r in zip(cases, results):
        rd = Path(c["run_dir"])
        status = r.get("status", "failed")
        if status == "done" and r.get("times") is not None and not (rd / "vbar.npz").exists():
            from warpgran.paths import atomic_file

            with atomic_file(rd / "vbar.npz") as fh:
                np.savez(fh, times=np.asarray(r["times"], float), vbar=np.asarray(r["vbar"], float))
        times = r.get("times")
        reserved = ("times", "vbar", "status", "message", "device", "run_id", "case", "format", "batch", "runner",
                    "host", "worker", "finished", "t_end", "n_samples", "device_name", "solver")
        extra = {k: v for k, v in r.items() if k not in reserved
                 and (v is None or isinstance(v, (str, int, float, bool)))}
        summary = dict(format=SUMMARY_FORMAT, run_id=c["run_id"], status=status, message=r.get("message", ""),
                       case=dict(identity=identity(c), groups=c.get("groups", []), t1_nominal=c.get("t1_nominal"),
                                 duration_t1=c.get("duration_t1")),
                       **{**{k: None for k in ("n_grains", "steps", "wall_s", "dt", "h_base", "surface")}, **extra},
                       t_end=float(times[-1]) if times is not None and len(times) else None,
                       n_samples=len(times) if times is not None else 0, device=str(device), device_name=name,
                       solver=None if solver_options is None else dataclasses.asdict(solver_options),
                       host=socket.gethostname(), worker=_worker_address(),
                       batch=dict(index=batch, size=len(cases), wall_s=wall, workdir=wd.name),
                       runner=f"{getattr(runner, '__module__', '?')}.{getattr(runner, '__name__', repr(runner))}",
                       finished=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
        write_json(rd / SUMMARY, summary)
        out.append(summary)
    mine = {s["run_id"]: s for s in out}
    return [finished.get(c["run_id"]) or mine[c["run_id"]] for c in whole]


def _unusable_file(e: BaseException) -> bool:
    """``e`` is a ``warpgran.checkpoint.CheckpointError``: a checkpoint or prepared state that cannot be used (corrupt,
    truncated, another batch's, an older format); it names the file and ends the study with exit status 2, not as
    failed runs (a rerun would meet the same file). Only a module that was imported can have raised one."""
    mod = sys.modules.get("warpgran.checkpoint")
    return mod is not None and isinstance(e, mod.CheckpointError)


def default_runner():
    """``warpgran.batch.run_batch`` when it exists, else :func:`warpgran.studies.serial_runner.run_batch_serial`."""
    try:
        return importlib.import_module("warpgran.batch").run_batch
    except (ImportError, AttributeError):
        from .serial_runner import run_batch_serial

        return run_batch_serial


def check_runner(runner, solver_options) -> None:
    """ValueError (naming the runner) if ``solver_options`` are given to a runner that does not take them."""
    if solver_options is not None and not _accepts(runner, "solver_options"):
        name = f"{getattr(runner, '__module__', '?')}.{getattr(runner, '__name__', repr(runner))}"
        raise ValueError(f"the batch runner {name} takes no solver_options (--scheme, --cell-list, --no-graph): "
                         f"give it a solver_options keyword, or run without them")


def run_sweep(spec: Spec, *, out, device: str = "cpu", runner=None, client=None, max_grains: int | None = None,
              max_scenes: int | None = None, progress=None, wall_limit: float | None = None,
              solver_options=None) -> dict:
    """Run the spec's pending cases (module docstring) and return the index {name, device, runs: [...]}.

    runner: the batch runner (default :func:`default_runner`). client: a ``distributed.Client`` (one task per
    batch), or None for the local executor. max_grains / max_scenes: override [batch]. wall_limit [s]: the local
    executor starts no batch after it and gives a runner that takes ``wall_limit`` what is left of it (each Dask
    task gets all of it); runs left over are "incomplete" or "pending", continued by a rerun. ``progress(info)``
    gets dicts {event: "start" | "advance" | "end", batch, n_batches, run_ids, done, total} (advance: the
    runner's progress(done, total); only from the local executor). ``solver_options``: a
    ``warpgran.solver.SolverOptions`` for every batch (None: the solver's defaults; :func:`execute_batch`), carried
    by each Dask task."""
    runner = runner or default_runner()
    check_runner(runner, solver_options)  # before anything is written
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if spec.text:
        from warpgran.paths import atomic_file

        with atomic_file(out / "spec.toml") as fh:
            fh.write(spec.text.encode())
    cases = expand(spec, out)
    todo = [c for c in cases if not is_done(c)]
    kind = "cuda" if str(device).startswith("cuda") else "cpu"
    mg = max_grains or spec.batch.get("max_grains") or DEFAULT_MAX_GRAINS[kind]
    ms_ = max_scenes or spec.batch.get("max_scenes") or 256
    batches = pack(todo, max_grains=mg, max_scenes=ms_)
    log.info("%s: %d runs, %d finished, %d to run in %d batch(es) on %s", spec.name, len(cases),
             len(cases) - len(todo), len(todo), len(batches), device)
    index_path = out / "sweep.json"

    def write_index():
        runs = []
        for c in cases:
            s = read_summary(c["run_dir"]) or {}
            runs.append(dict(run_id=c["run_id"], status=s.get("status", "pending"), message=s.get("message", ""),
                             run_dir=str(Path(c["run_dir"]).relative_to(out)), groups=c["groups"]))
        index = dict(name=spec.name, spec=str(spec.path) if spec.path else None, device=str(device), runs=runs)
        write_json(index_path, index)
        return index

    def note(event, k, batch, done=None, total=None):
        if progress is not None:
            progress(dict(event=event, batch=k, n_batches=len(batches), run_ids=[c["run_id"] for c in batch],
                          done=done, total=total))

    workdir = out / "work"
    workdir.mkdir(exist_ok=True)
    t_start = time.perf_counter()
    if client is None:
        for k, b in enumerate(batches):
            left = None if wall_limit is None else wall_limit - (time.perf_counter() - t_start)
            if left is not None and left <= 0:
                log.info("wall limit of %g s reached: %d batch(es) left for a rerun", wall_limit, len(batches) - k)
                break
            note("start", k, b)
            cb = (lambda done, total, k=k, b=b: note("advance", k, b, done, total)) if progress else None
            execute_batch(runner, b, device=device, workdir=workdir, progress=cb, batch=k, wall_limit=left,
                          solver_options=solver_options)
            note("end", k, b)
            write_index()
    else:
        from dask.distributed import as_completed

        res = {"GPU": 1} if kind == "cuda" else None
        futs = {}
        for k, b in enumerate(batches):
            f = client.submit(execute_batch, runner, b, device=device, workdir=workdir, batch=k, resources=res,
                              wall_limit=wall_limit, solver_options=solver_options,
                              pure=False, key=f"warpgran-batch-{k}-{os.getpid()}-{time.time_ns()}")
            futs[f] = k
            note("start", k, b)
        for f in as_completed(list(futs)):
            k = futs.pop(f)
            f.result()
            # let go of the finished task at once: a result that the client no longer wants is not computed
            # again when the worker that holds it is lost (execute_batch would then skip its finished runs)
            f.release()
            del f
            note("end", k, batches[k])
            write_index()
    return write_index()


def start_dask(address: str, *, device: str, workers: int | None = None, processes: bool = True):
    """A ``distributed.Client``: ``address = "local"`` starts a LocalCluster (on CUDA: one worker per card,
    each declaring GPU = 1 and given its card; on the CPU: ``workers`` workers, default 2), else joins the
    scheduler at ``address``. Returns (client, cluster or None)."""
    from dask.distributed import Client, LocalCluster

    if address != "local":
        return Client(address), None
    kw = {}
    if str(device).startswith("cuda"):
        import warp as wp

        n = workers or max(1, wp.get_cuda_device_count())
        kw["resources"] = {"GPU": 1}
    else:
        n = workers or 2
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=None, **kw)
    client = Client(cluster)
    if str(device).startswith("cuda"):
        for i, addr in enumerate(sorted(client.scheduler_info()["workers"])):
            client.run(_assign_device, f"cuda:{i}", workers=[addr])
    return client, cluster


# ----------------------------------------------------------------------------- command


class _Bars:
    """Progress of the command: a bar per batch (tqdm when installed, else a line on stderr)."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.bars = {}
        self.tqdm = None
        if sys.stderr.isatty():  # a bar on a terminal only: a redirected log gets plain lines, no \r
            try:
                from tqdm import tqdm

                self.tqdm = tqdm
            except ImportError:
                pass
        self.last = 0.0

    def __call__(self, info: dict) -> None:
        if self.quiet:
            return
        k, n, ev = info["batch"], info["n_batches"], info["event"]
        label = f"batch {k + 1}/{n} ({len(info['run_ids'])} run{'s' if len(info['run_ids']) != 1 else ''})"
        if self.tqdm is not None:
            if ev == "start":
                self.bars[k] = self.tqdm(total=1.0, desc=label, unit="", bar_format="{l_bar}{bar}| {elapsed}<{remaining}")
            elif ev == "advance" and k in self.bars:
                b = self.bars[k]
                b.total = float(info["total"] or 1.0)
                b.n = float(info["done"] or 0.0)
                b.refresh()
            elif ev == "end" and k in self.bars:
                b = self.bars.pop(k)
                b.n = b.total
                b.close()
            return
        now = time.monotonic()
        if ev == "advance":
            if now - self.last < 2.0:
                return
            frac = (info["done"] or 0.0) / (info["total"] or 1.0)
            print(f"warpgran: study: {label}: {100 * frac:5.1f} %", file=sys.stderr, flush=True)
        else:
            print(f"warpgran: study: {label}: {'started' if ev == 'start' else 'finished'}", file=sys.stderr, flush=True)
        self.last = now


# the command's exit statuses: the study's meaning of each of warpgran's (``warpgran.cli.EXIT_CODES``, README table)
STUDY_EXIT_CODES = {
    0: "every run done (and the analysis written)",
    1: "a run failed (its summary.json says why; a rerun runs it again), or the analysis found nothing to analyse",
    2: "invalid spec, arguments or --out; a batch checkpoint or prepared state that cannot be used (corrupt, "
       "truncated, another batch's, an older format without a digest: the message names the file; delete it to "
       "restart that batch)",
    3: "runs left incomplete or pending by --wall-limit: finished runs are kept; run the same command again to "
       "continue",
    4: "another warpgran study writes the same --out (its pid is named; the lock file is OUT/study.lock)",
    70: "internal error (a bug: please report it; WARPGRAN_TRACEBACK=1 shows the traceback)",
    130: "interrupted (SIGINT): finished runs are kept; run the same command again to continue",
}


class _Parser(argparse.ArgumentParser):
    """``warpgran study``'s parser: an argument error is one line ``warpgran: study: ...`` (exit 2)."""

    def error(self, message):
        self.exit(2, f"warpgran: study: {message}\n")


def _exit_epilog() -> str:
    from warpgran.cli_common import exit_epilog

    return exit_epilog(STUDY_EXIT_CODES)


def make_parser() -> argparse.ArgumentParser:
    from warpgran.cli_common import add_solver_arguments

    p = _Parser(prog="warpgran study", description="Run a sweep of chute flows from a TOML spec (batched, "
                "resumable) and analyse it (T1 per run, Eq. (13), Fig. 6).", epilog=_exit_epilog(),
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="sweep spec: a TOML file, or a packaged spec name (" + ", ".join(packaged_specs())
                   + ")")
    p.add_argument("--device", default="cpu", help="cpu or cuda:0 (cuda: one card per Dask worker)")
    p.add_argument("--dask", metavar="local|tcp://HOST:PORT", help="run batches on Dask: start a LocalCluster "
                   "or join a scheduler")
    p.add_argument("--workers", type=int, help="workers of --dask local (default: CUDA cards, or 2 on the CPU)")
    p.add_argument("--out", help="study directory (default: study_<name> in the working directory)")
    p.add_argument("--max-grains", type=int, help="grains per batch (overrides [batch] max_grains)")
    p.add_argument("--max-scenes", type=int, help="scenes per batch (overrides [batch] max_scenes)")
    p.add_argument("--runner", choices=("auto", "serial", "batch"), default="auto",
                   help="batch runner: warpgran.batch.run_batch (batch), the serial reference, or batch if present")
    p.add_argument("--wall-limit", type=float, metavar="S", help="stop after S seconds of wall time (runs left are "
                   "checkpointed where the runner can; run the same command again to continue)")
    p.add_argument("--dry-run", action="store_true", help="list the runs and batches, run nothing")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--no-analysis", action="store_true", help="run the sweep only")
    g.add_argument("--analysis-only", action="store_true", help="analyse the finished runs, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_solver_arguments(p)  # --scheme, --cell-list / --no-cell-list, --no-graph: as warpgran run
    return p


def _runner(name: str):
    if name == "serial":
        from .serial_runner import run_batch_serial

        return run_batch_serial
    if name == "batch":
        return importlib.import_module("warpgran.batch").run_batch
    return default_runner()


def _sweep(a, spec, out: Path, runner, err, solver_options=None) -> int:
    """The sweep of ``warpgran study`` (under the study lock): 0 all done, 1 some failed, 2 a batch checkpoint or
    prepared state that cannot be used (``CheckpointError``), 3 some left, 130 interrupted."""
    client = cluster = None
    t0 = time.perf_counter()
    try:
        if a.dask:
            client, cluster = start_dask(a.dask, device=a.device, workers=a.workers)
        index = run_sweep(spec, out=out, device=a.device, runner=runner, client=client, max_grains=a.max_grains,
                          max_scenes=a.max_scenes, progress=_Bars(a.quiet), wall_limit=a.wall_limit,
                          solver_options=solver_options)
    except KeyboardInterrupt:
        return err(f"interrupted; finished runs are kept in {out}: run the same command again to continue", 130)
    except ValueError as e:
        if not _unusable_file(e):
            raise
        return err(str(e), 2)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    bad = [r for r in index["runs"] if r["status"] != "done"]
    print(f"warpgran: study: {len(index['runs']) - len(bad)}/{len(index['runs'])} runs done in {out} "
          f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    for r in bad:
        print(f"warpgran: study: {r['run_id']}: {r['status']}: {r['message']}", file=sys.stderr)
    rc = 1 if any(r["status"] == "failed" for r in bad) else (3 if bad else 0)
    return rc


def main(argv=None) -> int:
    p = make_parser()
    try:
        a = p.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)

    def err(msg, code=2):
        print(f"warpgran: study: {msg}", file=sys.stderr)
        return code

    try:
        spec = load_spec(a.spec)
    except SpecError as e:
        return err(str(e))
    from warpgran.cli_common import solver_options

    try:
        options = solver_options(a)  # the flags over WARPGRAN_SCHEME, WARPGRAN_CELL_LIST, WARPGRAN_GRAPH
    except ValueError as e:
        return err(str(e))
    if a.wall_limit is not None and not a.wall_limit > 0:
        return err(f"--wall-limit = {a.wall_limit}: a number of seconds > 0")
    for opt in ("max_grains", "max_scenes", "workers"):
        v = getattr(a, opt)
        if v is not None and v <= 0:
            return err(f"--{opt.replace('_', '-')} = {v}: an integer > 0")
    out = Path(a.out or f"study_{spec.name}")
    if not a.analysis_only and not a.dry_run:
        try:
            import warp as wp

            wp.config.log_level = wp.LOG_WARNING
            wp.config.quiet = True
            wp.get_device(a.device)
        except Exception:  # noqa: BLE001 - any failure to find the device
            return err(f"--device = {a.device!r}: not available here")
    if a.dask and not a.analysis_only and not a.dry_run:
        if importlib.util.find_spec("distributed") is None:
            return err("--dask needs dask.distributed: pip install 'warpgran[dask]' (the dask extra)")
    try:
        runner = _runner(a.runner)
    except (ImportError, AttributeError):
        return err("--runner batch: warpgran.batch.run_batch is not available in this version")
    try:
        check_runner(runner, options)
    except ValueError as e:
        return err(str(e))
    cases = expand(spec, out)
    if a.dry_run:
        kind = "cuda" if a.device.startswith("cuda") else "cpu"
        todo = [c for c in cases if not is_done(c)]
        batches = pack(todo, max_grains=a.max_grains or spec.batch["max_grains"] or DEFAULT_MAX_GRAINS[kind],
                       max_scenes=a.max_scenes or spec.batch["max_scenes"])
        print(f"{spec.name}: {len(cases)} runs ({len(cases) - len(todo)} finished), {len(batches)} batch(es):")
        total = 0.0
        for k, b in enumerate(batches):
            dt = case_scene(b[0]).dt
            n = sum(estimate_grains(c) for c in b)
            gs = sum(estimate_grains(c) * c["duration"] / dt for c in b)
            total += gs
            print(f"  batch {k + 1}: {len(b)} runs, ~{n} grains, up to {max(c['duration'] for c in b) / dt:.3g} steps "
                  f"(dt {dt:.3g} s), ~{gs:.3g} grain-steps: "
                  + ", ".join(c["run_id"] for c in b[:3]) + (" ..." if len(b) > 3 else ""))
        print(f"  total ~{total:.3g} grain-steps")
        return 0
    studies_log = logging.getLogger("warpgran.studies")  # this command's own messages only (not Dask's)
    mine = [h for h in studies_log.handlers if getattr(h, "_warpgran_study", False)]
    if mine:  # an earlier call in this process (tests, notebooks): today's stderr, not that call's
        mine[0].stream = sys.stderr  # (not setStream: it flushes the old stream, which may be closed)
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("warpgran: study: %(message)s"))
        handler._warpgran_study = True
        studies_log.addHandler(handler)
    studies_log.setLevel(logging.INFO)
    studies_log.propagate = False  # not also as "warpgran: ..." (warpgran.workflow.configure_logging)
    rc = 0
    if not a.analysis_only:
        from warpgran.paths import LockedError, PathError, RunLock

        if out.exists() and not out.is_dir() or out.is_symlink():
            return err(f"--out {out}: is {'a symbolic link' if out.is_symlink() else 'a file'}; give a directory "
                       f"(new or of this study)")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            return err(f"--out {out}: {e.strerror}")
        lock = RunLock([out / "study.lock"])  # one study writes OUT at a time
        try:
            lock.acquire()
        except LockedError as e:
            return err(str(e), 4)
        except PathError as e:
            return err(str(e))
        try:
            rc = _sweep(a, spec, out, runner, err, solver_options=options)
        finally:
            lock.release()
        if rc in (2, 130):  # an unusable batch checkpoint or prepared state, or Ctrl-C: no analysis
            return rc
    if not a.no_analysis:
        from . import t1_analysis

        command = "warpgran study " + " ".join(sys.argv[2:] if argv is None else argv)
        try:
            study = t1_analysis.analyse_study(out, options=spec.analysis)
        except ValueError as e:  # nothing to analyse: 1, or 3 where runs are left for a rerun (--wall-limit)
            return err(f"analysis: {e}", 3 if rc == 3 else 1)
        t1_analysis.write_results(study, out, command=command, device=a.device)
        print(t1_analysis.summary_text(study))
        print(f"warpgran: study: wrote {out / 't1_study.json'}, {out / 't1_study.md'}"
              + (f", {out / 'fig6.png'}" if (out / "fig6.png").exists() else ""), file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
