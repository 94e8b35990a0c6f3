"""Bit-identity guard for refactors of the engine: run a fixed set of small CPU cases and save (``dump``) or
compare (``compare``) every array they produce.

A case is a feature set (dimension, precision, contact law, tangential model, rotation, base, wall, damping law,
tangential dashpot) run under each kernel scheme and both neighbour searches; each run saves the whole device
state after a few hundred steps (positions, velocities, forces, torques, half-step velocities, Verlet lists and
shear history), the contact pressure and count of every grain, and one depth profile. A batch of two scenes
(2D and 3D) is saved as well. The script uses only public entry points that predate the kernel split, so the
same file runs against an older source tree::

    git archive cc06303 | tar -x -C /tmp/ref
    PYTHONPATH=/tmp/ref python benchmarks/golden.py dump /tmp/ref.npz     # the reference tree
    python benchmarks/golden.py dump /tmp/new.npz                          # this tree
    python benchmarks/golden.py compare /tmp/ref.npz /tmp/new.npz          # exit 1 on any differing bit

``hashes`` writes one SHA-256 per run (over all its arrays) with the Warp version and the CPU's vector features:
``tests/golden/hashes.json``, made from the code before the kernel split (commit cc06303), which
tests/test_golden.py checks on a rotating subset of the runs.

Bit identity holds for one Warp version on one kind of CPU (the CPU code generator decides the rounding of fused
operations); compare dumps made with the same Warp.
"""

import argparse
import hashlib
import json
import sys

import numpy as np

SCENE2D = "warpgran/scenes/chute_small.toml"
SCENE3D = "warpgran/scenes/paper3d_h24_w16.toml"

# (name, dim, scene overrides): every switch of kernels.Features away from its default at least once
CASES = [
    ("2d_f32_hm_history", 2, {"scene": {"precision": "float32"}}),
    ("2d_f64_hm_history", 2, {"scene": {"precision": "float64"}}),
    ("2d_mixed_hm_history", 2, {"scene": {"precision": "mixed"}}),
    ("2d_linear_viscous", 2, {"scene": {"precision": "float64"},
                              "contact": {"law": "linear", "tangential": "viscous", "linear_damping": 0.5}}),
    ("2d_mixed_norotation", 2, {"scene": {"precision": "mixed"}, "contact": {"rotation": False}}),
    ("2d_f64_nobase", 2, {"scene": {"precision": "float64"}, "base": {"enabled": False}}),  # free fall only
    ("2d_frictionless", 2, {"scene": {"precision": "float64"}, "material": {"friction": 0.0}}),
    ("2d_rigid_tsuji_tdamp", 2, {"scene": {"precision": "mixed"}, "base": {"wall": "rigid"},
                                 "contact": {"damping_law": "tsuji", "tangential_damping": 0.5}}),
    ("2d_viscoelastic", 2, {"scene": {"precision": "float64"},
                            "contact": {"damping_law": "viscoelastic", "viscoelastic_damping": 2.0e4}}),
    ("3d_mixed_hm_history", 3, {"scene": {"precision": "mixed"}}),
    ("3d_f64_rigid_tdamp", 3, {"scene": {"precision": "float64"}, "base": {"wall": "rigid"},
                               "contact": {"tangential_damping": 0.3}}),
]
SCHEMES = ("two_pass", "fused", "per_contact")
STEPS = 1600  # 0.25 s: the loose lattice falls onto the base and collides (several rebuilds and graph launches)


def _scene(dim: int, over: dict):
    from warpgran import scene as sc

    if dim == 2:
        base = {"scene": {"seed": 2}, "box": {"length": 12.0}, "packing": {"height": 5.0},
                "material": {"youngs_modulus": 1.0e7}, "gravity": {"theta": 24.0, "schedule": "constant"}}
        path = SCENE2D
    else:
        base = {"scene": {"seed": 2}, "box": {"length": 6.0, "width": 5.0}, "packing": {"height": 3.0},
                "material": {"youngs_modulus": 1.0e7}, "gravity": {"theta": 24.0, "schedule": "constant"}}
        path = SCENE3D
    for k, v in over.items():
        base.setdefault(k, {}).update(v)
    return sc.load(path).replace(**base)


def _state_arrays(state, prefix: str, out: dict) -> None:
    import warp as wp

    for name, value in vars(state).items():
        if isinstance(value, wp.array):
            out[f"{prefix}/{name}"] = value.numpy()


def _profile_arrays(sim, prefix: str, out: dict) -> None:
    from warpgran.measure import SlabProfiler

    p = SlabProfiler(sim).profile()
    for name, value in vars(p).items():
        if isinstance(value, np.ndarray) or isinstance(value, (int, float)):
            out[f"{prefix}/profile/{name}"] = np.asarray(value)


COMBOS = [(scheme, cells) for scheme in SCHEMES for cells in (False, True)]


def run_cases(out: dict, *, only: str | None = None, rotate: bool = False) -> None:
    """Every case under every (scheme, neighbour search); ``rotate``: case i under ``COMBOS[i % 6]`` only (each
    combination still runs on one or more feature sets)."""
    from warpgran.simulation import Simulation

    for i, (name, dim, over) in enumerate(CASES):
        if only and only not in name:
            continue
        scene = _scene(dim, over)
        for scheme, cells in [COMBOS[i % len(COMBOS)]] if rotate else COMBOS:
            sim = Simulation(scene, device="cpu", keep_last_good=False)
            sim.solver.scheme = scheme
            sim.solver.cell_list = cells
            sim.run(STEPS, output_every=STEPS)
            prefix = f"{name}/{scheme}/{'cells' if cells else 'grid'}"
            _state_arrays(sim.state, prefix, out)
            p, c = sim.contact_pressure()
            out[f"{prefix}/contact_pressure"], out[f"{prefix}/coordination"] = p, c
            _profile_arrays(sim, prefix, out)
            if (scheme, cells) == COMBOS[0]:
                print(f"{name}: {np.count_nonzero(c) / len(c):.0%} of the grains in contact", file=sys.stderr)
        print(f"{name}: done", file=sys.stderr, flush=True)


BATCHES = ((2, "float64"), (2, "mixed"), (3, "mixed"))


def run_batches(out: dict, *, which=BATCHES) -> None:
    from warpgran.batch import Batch

    for dim, prec in which:
        a = _scene(dim, {"scene": {"precision": prec, "seed": 3}, "gravity": {"theta": 26.0}})
        b = _scene(dim, {"scene": {"precision": prec, "seed": 4}, "packing": {"height": 4.0},
                         "gravity": {"theta": 18.0}})
        steps = STEPS  # a whole number of time.check_every
        for cells in (False, True):
            batch = Batch.from_scenes([a, b], device="cpu", durations=[steps * a.dt] * 2,
                                      every=[100 * a.dt] * 2, profile_every=2, cell_list=cells)
            batch.run()
            prefix = f"batch{dim}d_{prec}/{'cells' if cells else 'grid'}"
            _state_arrays(batch.state, prefix, out)
            for k, m in enumerate(batch.members):
                out[f"{prefix}/m{k}/vbar"] = np.asarray(m.vbar if hasattr(m, "vbar") else [])
                for j, p in enumerate(m.profiles):
                    for key, value in vars(p).items():
                        if isinstance(value, np.ndarray):
                            out[f"{prefix}/m{k}/p{j}/{key}"] = value
        print(f"batch {dim}d {prec}: done", file=sys.stderr, flush=True)


def group_of(key: str) -> str:
    """The run an array belongs to: ``case/scheme/search`` or ``batchNd_precision/search``."""
    parts = key.split("/")
    return "/".join(parts[:2] if parts[0].startswith("batch") else parts[:3])


def platform_key() -> dict:
    """What bit identity depends on besides the code: the Warp version and the CPU's vector features."""
    import warp as wp

    try:
        flags = set(open("/proc/cpuinfo").read().split())
    except OSError:
        flags = set()
    import platform

    return {"warp": wp.__version__, "machine": platform.machine(),
            "cpu_features": sorted(flags & {"fma", "avx2", "avx512f"})}


def hashes(arrays: dict) -> dict:
    """One SHA-256 per run over its arrays (names, dtypes, shapes and bytes, in name order)."""
    groups: dict = {}
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h = groups.setdefault(group_of(key), hashlib.sha256())
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return {g: h.hexdigest() for g, h in groups.items()}


def compare(ref_path: str, new_path: str) -> int:
    ref, new = np.load(ref_path), np.load(new_path)
    missing = sorted(set(ref.files) - set(new.files))
    extra = sorted(set(new.files) - set(ref.files))
    bad = []
    for key in sorted(set(ref.files) & set(new.files)):
        a, b = ref[key], new[key]
        if a.shape != b.shape or a.dtype != b.dtype or a.tobytes() != b.tobytes():
            bad.append(key)
    print(f"{len(ref.files)} reference arrays, {len(new.files)} new: {len(bad)} differ, {len(missing)} missing, "
          f"{len(extra)} extra")
    for key in bad[:40]:
        print("  differs:", key)
    for key in missing[:20]:
        print("  missing:", key)
    return 1 if bad or missing else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump", help="run the cases and save every array to an npz file")
    d.add_argument("out")
    d.add_argument("--only", help="run the cases whose name contains this (no batches)")
    c = sub.add_parser("compare", help="exit 1 if any array of the reference differs or is missing")
    c.add_argument("ref")
    c.add_argument("new")
    h = sub.add_parser("hashes", help="one SHA-256 per run of a dump, with the platform, as JSON")
    h.add_argument("dump")
    h.add_argument("out")
    h.add_argument("--source", default="", help="what code made the dump (recorded)")
    a = p.parse_args(argv)
    if a.cmd == "compare":
        return compare(a.ref, a.new)
    if a.cmd == "hashes":
        z = np.load(a.dump)
        doc = {**platform_key(), "source": a.source, "steps": STEPS, "runs": hashes({k: z[k] for k in z.files})}
        with open(a.out, "w") as f:
            json.dump(doc, f, indent=1, sort_keys=True)
            f.write("\n")
        return 0
    out: dict = {}
    run_cases(out, only=a.only)
    if not a.only:
        run_batches(out)
    np.savez(a.out, **out)
    print(f"{len(out)} arrays -> {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
