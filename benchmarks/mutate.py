"""Mutation check of the physics code (not a test, not in CI: about an hour on one CPU core).

    python benchmarks/mutate.py [--timeout 600] [--only NAME,...] [--out docs/mutation.md] [--tests "..."]

Copies the tree (git-tracked files) to a temporary directory, and for each mutation of ``MUTATIONS`` (one formula of
warpgran/contact.py, warpgran/kernels/ (contact_law, integrator, geometry, neighbors), warpgran/scene.py or warpgran/theory changed: a sign, a factor, a missing
term) applies it to that copy only, runs a fast subset of the CPU suite there with ``-x`` (stop at the first failure)
under a per-mutant timeout, and records which test caught it. A mutant that no test catches is a survivor.
The unmutated copy runs first and must pass. Writes a markdown report (command, date, CPU, per mutant: file, what
changed, caught by, seconds). The working tree itself is never modified.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the CPU subset, fastest first (-x stops at the first failure, so a mutant caught early costs little)
TESTS = ("tests/test_theory.py tests/test_scene.py tests/test_contact_physics.py tests/test_verification.py "
         "tests/test_t1_analysis.py tests/test_run.py")

# (name, file, old text, new text, what it breaks): each old text must occur exactly once in the file
MUTATIONS = [
    # --- contact.py: coefficients and closed forms
    ("hertz_kn_nu_sign", "warpgran/contact.py", "(3.0 * (1.0 - poisson_ratio**2))", "(3.0 * (1.0 + poisson_ratio**2))",
     "Hertz k_n with 1 + nu^2 for 1 - nu^2"),
    ("hertz_kn_factor", "warpgran/contact.py", "return math.sqrt(2.0) * youngs_modulus / (3.0",
     "return 2.0 * youngs_modulus / (3.0", "Hertz k_n: 2 for sqrt(2)"),
    ("kt_paper_halved", "warpgran/contact.py", '{"paper": 2.0 * math.sqrt(2.0),', '{"paper": math.sqrt(2.0),',
     "k_t of the paper's convention halved"),
    ("kt_mindlin_doubled", "warpgran/contact.py", '"mindlin": math.sqrt(2.0)}', '"mindlin": 2.0 * math.sqrt(2.0)}',
     "k_t of the Mindlin convention doubled"),
    ("sphere_inertia", "warpgran/contact.py", "return m, 0.4 * m * r**2", "return m, 0.5 * m * r**2",
     "sphere moment of inertia 1/2 m r^2 for 2/5"),
    ("disk_mass_thickness", "warpgran/contact.py", "m = math.pi * r**2 * thickness * density",
     "m = math.pi * r**2 * density", "disk mass without its length"),
    ("linear_kt_ratio", "warpgran/contact.py", "c.linear_stiffness * c.linear_tangential_ratio, c.linear_damping",
     "c.linear_stiffness, c.linear_damping", "linear law: k_t = k_n (ratio ignored)"),
    ("stable_dt_factor", "warpgran/contact.py", "bound = 2.0 * (math.sqrt(1.0 + zeta**2) - zeta) / omega_n",
     "bound = 3.0 * (math.sqrt(1.0 + zeta**2) - zeta) / omega_n", "stability bound 1.5x too large"),
    # --- scene.py: the paper's units
    ("damping_x3", "warpgran/contact.py", "return float(gamma * g.diameter * math.sqrt(g.density * m.youngs_modulus))",
     "return float(3.0 * gamma * g.diameter * math.sqrt(g.density * m.youngs_modulus))", "normal damping gamma three times too strong"),
    ("dt_units", "warpgran/scene.py", "self.time.dt_factor * g.diameter * math.sqrt(g.density / self.material.youngs_modulus)",
     "self.time.dt_factor * math.sqrt(g.density / self.material.youngs_modulus)", "dt without the factor d"),
    # --- kernels/contact_law.py: forces
    ("damping_sign", "warpgran/kernels/contact_law.py", "fn = a * (kn * xi - cn * vn)", "fn = a * (kn * xi + cn * vn)",
     "Hertz damping sign flipped (pushes the approach)"),
    ("damping_kernel_x3", "warpgran/kernels/contact_law.py", "fn = a * (kn * xi - cn * vn)", "fn = a * (kn * xi - F(3.0) * cn * vn)",
     "Hertz damping x3 in the kernel"),
    ("hertz_R_factor2", "warpgran/kernels/contact_law.py", "a = wp.sqrt(F(2.0) * ra * rb / rsum * xi)",
     "a = wp.sqrt(ra * rb / rsum * xi)", "sqrt(R xi) with R* for the harmonic mean R (missing factor 2)"),
    ("no_clamp", "warpgran/kernels/contact_law.py", "fn = wp.max(fn, F(0.0))", "fn = fn + F(0.0)",
     "normal force not clamped at 0 (attractive damping)"),
    ("linear_damping_sign", "warpgran/kernels/contact_law.py", "fn = kn * xi - cn * vn", "fn = kn * xi + cn * vn",
     "linear dashpot sign flipped"),
    ("coulomb_2d", "warpgran/kernels/contact_law.py", "ft = -kt * s_new\n            if wp.abs(ft) > fmax:",
     "ft = -kt * s_new\n            if wp.abs(ft) > F(2.0) * fmax:",
     "2D Coulomb cap at 2 mu F_n"),
    ("coulomb_3d", "warpgran/kernels/contact_law.py", "ft = -kt * s_new\n            fl = wp.length(ft)\n            if fl > fmax:",
     "ft = -kt * s_new\n            fl = wp.length(ft)\n            if fl > F(2.0) * fmax:", "3D Coulomb cap at 2 mu F_n"),
    ("slide_history_sign_2d", "warpgran/kernels/contact_law.py", "s_new = -ft / kt", "s_new = ft / kt",
     "2D sliding: shear history reset with the wrong sign"),
    ("spring_3d_sign", "warpgran/kernels/contact_law.py", "s_new = s_t + vt * dt\n            ft = -kt * s_new\n",
     "s_new = s_t - vt * dt\n            ft = -kt * s_new\n",
     "3D shear spring integrates -v_t"),
    ("spring_2d_dt", "warpgran/kernels/contact_law.py", "s_new = s + wp.dot(vt, t) * dt", "s_new = s + wp.dot(vt, t) * dt * F(0.5)",
     "2D shear spring integrates v_t dt/2"),
    ("torque_sign", "warpgran/kernels/contact_law.py", "ta = -la * nf", "ta = la * nf", "torque on a with the wrong sign"),
    ("lever_arm", "warpgran/kernels/contact_law.py", "la = ra - F(0.5) * xi", "la = ra",
     "lever arm r instead of r - xi/2 (angular momentum not conserved)"),
    ("spin_slip_sign", "warpgran/kernels/contact_law.py", "vc = dv - w_cross_n(la * wa + lb * wb, n)",
     "vc = dv + w_cross_n(la * wa + lb * wb, n)", "contact-point velocity with spin of the wrong sign"),
    ("viscous_ct", "warpgran/kernels/contact_law.py", "ft = vt * (-wp.min(mu * fn, c * vtl) / vtl)",
     "ft = vt * (-wp.min(mu * fn, F(2.0) * c * vtl) / vtl)", "viscous tangential friction 2 c_t"),
    # --- kernels/integrator.py, geometry.py, neighbors.py: integrator and neighbours
    ("half_kick_dt", "warpgran/kernels/integrator.py", "h = F(0.5) * dt", "h = dt", "a full kick for each half kick"),
    ("gravity_sign", "warpgran/kernels/integrator.py", "vn = vi + vel(h * (fsum * im + g))", "vn = vi + vel(h * (fsum * im - g))",
     "gravity with the wrong sign"),
    ("spin_kick", "warpgran/kernels/integrator.py", "wn = wi + h * ii * tsum", "wn = wi + F(2.0) * h * ii * tsum",
     "angular kick twice too large"),
    ("min_image_x", "warpgran/kernels/geometry.py", "r[0] = dx[0] - box[0] * wp.round(dx[0] / box[0])", "r[0] = dx[0]",
     "no periodic image along x"),
    ("min_image_z", "warpgran/kernels/geometry.py", "r[2] = dx[2] - box[2] * wp.round(dx[2] / box[2])", "r[2] = dx[2]",
     "no periodic image along z"),
    ("list_no_skin", "warpgran/kernels/neighbors.py", "cut = ri + grains.radius[j] + skin", "cut = ri + grains.radius[j]",
     "neighbour list without the skin"),
    ("history_lost", "warpgran/kernels/neighbors.py", "                    s = old_lists.hist[m, i]",
     "                    s = hist_zero()",
     "shear history dropped at every neighbour rebuild"),
    ("allowance", "warpgran/kernels/integrator.py", "return (skin - reach * tau_g) / (F(2.0) * (F(1.0) + tau_g))",
     "return (skin - reach * tau_g) / (F(1.0) + tau_g)", "rebuild allowance skin instead of skin/2"),
    # --- theory
    ("t1_g_cos", "warpgran/theory/solution.py", "return p.beta * p.d * math.sqrt(p.g * math.cos(p.theta) / p.s)",
     "return p.beta * p.d * (p.g * math.cos(p.theta) / p.s)", "T1 with g cos(theta) for sqrt(g cos(theta))"),
    ("kappa_squared", "warpgran/theory/solution.py", "return 16.0 / (9.0 * k ** 2) * params.h ** 1.5",
     "return 16.0 / (9.0 * k) * params.h ** 1.5", "T_n with kappa_n for kappa_n^2"),
    ("h_power", "warpgran/theory/solution.py", "return 16.0 / (9.0 * k ** 2) * params.h ** 1.5",
     "return 16.0 / (9.0 * k ** 2) * params.h", "T_n ~ h for h^1.5"),
    ("bstar_sign", "warpgran/theory/solution.py", "(math.tan(p.theta) - math.tan(p.theta_r)) / (",
     "(math.tan(p.theta) + math.tan(p.theta_r)) / (", "b* with tan theta + tan theta_r"),
    ("fd_eta", "warpgran/theory/fd.py", "eta = p.beta * p.d * np.sqrt(rho * N_f)", "eta = p.beta * p.d * np.sqrt(N_f)",
     "finite-volume viscosity without rho"),
]


def copy_tree(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


def run_tests(tree: Path, tests: str, timeout: float, env: dict) -> tuple[str, float, str]:
    """(outcome, seconds, first failing test): outcome "passed", "caught", "timeout" or "error"."""
    t0 = time.time()
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
           "--tb=no", "-rf", *tests.split()]
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.time() - t0, ""
    dt = time.time() - t0
    if r.returncode == 0:
        return "passed", dt, ""
    m = re.search(r"^(?:FAILED|ERROR) (\S+)", r.stdout, re.M)
    if m:
        return "caught", dt, m.group(1)
    return "error", dt, (r.stdout + r.stderr).strip().splitlines()[-1][:200] if (r.stdout + r.stderr).strip() else ""


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=600.0, help="per mutant [s]")
    ap.add_argument("--only", default="", help="comma-separated mutation names")
    ap.add_argument("--tests", default=TESTS, help="pytest arguments of the subset")
    ap.add_argument("--out", default=str(ROOT / "docs" / "mutation.md"))
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or m[0] in args.only.split(",")]
    started = datetime.datetime.now()
    rows = []
    with tempfile.TemporaryDirectory(prefix="wg-mutate-") as tmp:
        tree = Path(tmp) / "tree"
        tree.mkdir()
        copy_tree(tree)
        env = {**os.environ, "PYTHONPATH": str(tree), "WARP_CACHE_PATH": str(Path(tmp) / "warp-cache"),
               "PYTHONDONTWRITEBYTECODE": "1"}
        env.pop("WARPGRAN_TEST_DEVICE", None)
        outcome, secs, _ = run_tests(tree, args.tests, 4 * args.timeout, env)
        print(f"unmutated: {outcome} in {secs:.0f} s", flush=True)
        if outcome != "passed":
            print("the unmutated tree must pass the subset", file=sys.stderr)
            return 1
        base_secs = secs
        for name, rel, old, new, what in chosen:
            path = tree / rel
            text = path.read_text()
            n = text.count(old)
            if n != 1:
                rows.append((name, rel, what, "not applied", f"text found {n} times", 0.0))
                print(f"{name}: not applied ({n} matches)", flush=True)
                continue
            path.write_text(text.replace(old, new))
            try:
                outcome, secs, test = run_tests(tree, args.tests, args.timeout, env)
            finally:
                path.write_text(text)
            rows.append((name, rel, what, outcome, test, secs))
            print(f"{name}: {outcome} {test} ({secs:.0f} s)", flush=True)
    caught = sum(r[3] == "caught" for r in rows)
    lines = [
        "# Mutation check of the physics code",
        "",
        f"Command: `python benchmarks/mutate.py --timeout {args.timeout:g}` (benchmarks/mutate.py: {len(MUTATIONS)} "
        "mutations of warpgran/contact.py, kernels/, scene.py and warpgran/theory, each applied to a temporary "
        "copy of the tree).",
        f"Date: {started:%Y-%m-%d %H:%M}; CPU: {cpu_name()} (Warp on the CPU, one thread); Python {platform.python_version()}.",
        f"Test subset, run with `-x` per mutant (the unmutated tree passes it in {base_secs:.0f} s): `{args.tests}`.",
        "",
        f"Caught: {caught} of {len(rows)}.",
        "",
        "| mutation | file | what it breaks | outcome | caught by | s |",
        "|---|---|---|---|---|---|",
    ]
    for name, rel, what, outcome, test, secs in rows:
        lines.append(f"| `{name}` | {rel} | {what} | {outcome} | {test.replace('|', '/')} | {secs:.0f} |")
    survivors = [r for r in rows if r[3] != "caught"]
    lines += ["", "## Survivors", ""]
    lines += [f"- `{r[0]}` ({r[3]}): {r[2]}" for r in survivors] or ["None."]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}: {caught} of {len(rows)} caught", flush=True)
    return 0 if not survivors else 3


if __name__ == "__main__":
    sys.exit(main())
