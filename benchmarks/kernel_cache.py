"""Compile here, without a GPU, the CUDA binaries of the Warp modules that a GPU workload loads, so that its first
launches on the card load them from the kernel cache instead of compiling them there (device time is scarce).

Each workload is run briefly on the CPU in this process (a quartz-stiffness study spec softened to E = 1e7 Pa,
one seed, one thin layer per scene and precision, a fraction of T1: the same feature sets, hence the same Warp
modules and hashes, as the card's run; the Young's modulus is a launch argument, not a compile-time one). Every
module that got loaded is then compiled ahead of time (``wp.compile_aot_module``) for sm_90 (H100 and H200) as CUBIN, and as PTX at
Warp's default PTX arch: which of the two a card loads depends on its driver (PTX when the driver is at least
Warp's CUDA toolkit). The CUDA files and their ``.meta`` go into one ``tar.xz`` for ``.gpu/one``.

    python benchmarks/kernel_cache.py --out .gpu/one/kcache.tar.xz [--spec studies/specs/quartz_gpu.toml ...]

On the card, before the run (a module whose hash differs, e.g. after a code change, is simply compiled there):

    mkdir -p /tmp/wgk && xz -d < .gpu/one/kcache.tar.xz | tar x -C /tmp/wgk && export WARP_CACHE_PATH=/tmp/wgk
"""

from __future__ import annotations

import argparse
import os
import sys
import tarfile
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tiny_spec(spec: Path, out: Path) -> Path:
    """``spec`` cut to one seed, 0.02 of a nominal T1 and E = 1e7 Pa, and to one run for each scene and precision
    its sets use (the feature set: a set's own ``scene`` or ``precision`` keeps a set of its own), the thinnest
    layer of the first set that uses them (TOML, written to ``out``)."""
    s = tomllib.loads(spec.read_text())
    st = s["study"]

    def scene(name):  # a scene file named relative to the spec's folder, from the folder the cut spec is written to
        return str((spec.parent / name).resolve()) if name.endswith(".toml") else name

    lines = ["[study]", f'name = "{st["name"]}_kcache"', f'scene = "{scene(st.get("scene", "paper_fig4_accel"))}"',
             f'precision = "{st.get("precision", "mixed")}"', "youngs_modulus = 1.0e7", "duration = 0.02",
             "every = 0.01", "seeds = [1]", ""]
    seen = set()
    for q in s["sets"]:  # d, h and theta are launch arguments, not compile-time ones
        key = (scene(q["scene"]) if "scene" in q else None, q.get("precision"))
        if key in seen:
            continue
        seen.add(key)
        lines += ["[[sets]]", f'group = "kcache {len(seen)}"', f"h = [{min(q['h'])}]", f"d = [{min(q['d'])}]",
                  f"theta = [{max(q['theta'])}]"]
        lines += [f'{k} = "{v}"' for k, v in zip(("scene", "precision"), key) if v is not None] + [""]
    p = out / spec.name
    p.write_text("\n".join(lines))
    return p


def loaded_modules():
    import warp as wp

    return [m for m in wp._src.context.user_modules.values() if m.execs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="the tar.xz to write")
    ap.add_argument("--spec", type=Path, action="append", help="study specs whose runs to compile for "
                    "(default: studies/specs/quartz_gpu.toml and quartz_lease.toml)")
    ap.add_argument("--scheme", default="fused", help="the force scheme the card's study uses (--scheme)")
    ap.add_argument("--arch", type=int, default=90, help="CUBIN arch (90: H100, H200)")
    args = ap.parse_args(argv)
    specs = args.spec or [ROOT / "studies/specs/quartz_gpu.toml", ROOT / "studies/specs/quartz_lease.toml"]
    with tempfile.TemporaryDirectory(prefix="wgk_") as tmp:
        return build(specs, Path(tmp), args)


def build(specs, tmp: Path, args) -> int:
    cache, work = tmp / "cache", tmp / "run"
    work.mkdir()
    os.environ["WARP_CACHE_PATH"] = str(cache)  # before warp is imported: this process's cache is the bundle
    import warp as wp

    wp.config.quiet = True
    from warpgran import cli
    from warpgran.paths import atomic_file

    t0 = time.time()
    for spec in specs:
        tiny = tiny_spec(spec, work)
        rc = cli.main(["study", str(tiny), "--device", "cpu", "--out", str(work / tiny.stem), "--quiet",
                       "--scheme", args.scheme])
        print(f"{spec.name}: CPU run rc={rc}, {time.time() - t0:.0f} s", file=sys.stderr)
        if rc != 0:  # the CPU run stands in for the card's: without it the cache would miss its modules
            print(f"{spec.name}: the CPU run failed; no cache written", file=sys.stderr)
            return 1
    mods = loaded_modules()
    print("loaded: " + ", ".join(m.name for m in mods), file=sys.stderr)
    ptx_arch = min(args.arch, wp._src.context.runtime.default_ptx_arch)
    n_ok = 0
    for m in mods:
        try:
            wp.compile_aot_module(m, arch=args.arch, use_ptx=False)
            wp.compile_aot_module(m, arch=ptx_arch, use_ptx=True)
            n_ok += 1
        except Exception as e:  # a module that cannot be compiled ahead of time is compiled on the card
            print(f"{m.name}: not compiled ({type(e).__name__}: {e})", file=sys.stderr)
    if n_ok == 0:
        print("no module compiled; no cache written", file=sys.stderr)
        return 1
    cuda_dirs = {p.parent for p in cache.rglob("*") if p.suffix in (".cubin", ".ptx")}
    keep = sorted(p for d in cuda_dirs for p in d.iterdir() if p.suffix in (".cubin", ".ptx", ".meta"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(args.out) as fh, tarfile.open(fileobj=fh, mode="w:xz", preset=9) as tar:
        for p in keep:
            tar.add(p, arcname=str(p.relative_to(cache)))
    print(f"{n_ok} of {len(mods)} loaded modules compiled for sm_{args.arch} (cubin) and sm_{ptx_arch} (ptx); "
          f"{len(keep)} files, {args.out.stat().st_size} bytes in {args.out}; {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
