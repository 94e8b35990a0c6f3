"""Packaging and layers: viz/ and studies/ (top-level folders of the repository) are the packages warpgran.viz and
warpgran.studies (pyproject.toml's package-dir) in an install, in an editable install and in a checkout that is only
on sys.path; nothing imports a top-level ``viz`` or ``studies``; the engine's command line imports no viz until a
viz command or option is used."""

import ast
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("warpgran", "viz", "studies", "benchmarks", "docs", "tests")


def _python(code: str, *, args=(), cwd=None, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=120, cwd=cwd, env=env)


def test_pyproject_installs_viz_and_studies_under_warpgran_and_lists_every_package():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert cfg["package-dir"] == {"warpgran.viz": "viz", "warpgran.studies": "studies"}
    where = {**{p: p.replace(".", "/") for p in cfg["packages"]}, **cfg["package-dir"]}
    folders = {str(p.parent.relative_to(ROOT)) for top in ("warpgran", "viz", "studies")
               for p in (ROOT / top).rglob("__init__.py")}
    assert set(where.values()) == folders  # every folder with an __init__.py is a listed package, and no other
    assert all(p == "warpgran" or p.startswith("warpgran.") for p in cfg["packages"])
    assert "specs/*.toml" in cfg["package-data"]["warpgran.studies"] and list((ROOT / "studies/specs").glob("*.toml"))


def test_editable_checkout_imports_the_repositorys_folders_as_warpgran_viz_and_studies():
    import importlib

    for name, path in (("warpgran.viz", "viz/__init__.py"), ("warpgran.viz.cli", "viz/cli.py"),
                       ("warpgran.studies", "studies/__init__.py"), ("warpgran.studies.sweep", "studies/sweep.py"),
                       ("warpgran.studies.serial_runner", "studies/serial_runner.py")):
        assert Path(importlib.import_module(name).__file__).resolve() == ROOT / path, name


def test_no_module_imports_a_top_level_viz_or_studies():
    bad = []
    for top in SOURCES:
        for f in sorted((ROOT / top).rglob("*.py")):
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module or ""]
                elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
                      in ("import_module", "__import__", "find_spec") and node.args
                      and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
                    names = [node.args[0].value]
                bad += [f"{f.relative_to(ROOT)}:{node.lineno}: {n}" for n in names
                        if n.split(".")[0] in ("viz", "studies")]
    assert not bad, bad


def test_a_checkout_on_sys_path_without_install_finds_warpgran_viz_and_studies(tmp_path):
    """PYTHONPATH=repo (the GPU machine's way): without site's .pth files (no editable finder), warpgran's own
    finder maps warpgran.viz and warpgran.studies to the checkout's folders; no top-level viz or studies."""
    import numpy

    site = str(Path(numpy.__file__).resolve().parents[1])  # the dependencies, without processing their .pth files
    res = _python(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r}); sys.path.append({site!r})
        import warpgran.viz.cli, warpgran.studies.sweep
        print(warpgran.viz.cli.__file__); print(warpgran.studies.sweep.__file__)
        assert not [m for m in sys.modules if m.split(".")[0] in ("viz", "studies")]
        assert not [f for f in sys.meta_path if "editable" in type(f).__module__.lower()]
    """, args=("-S",), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert [Path(x).resolve() for x in res.stdout.split()] == [ROOT / "viz/cli.py", ROOT / "studies/sweep.py"]


def test_engine_cli_imports_no_viz_and_runs_without_viz_rerun_or_matplotlib(tmp_path):
    """``make_parser()`` and a whole ``warpgran run`` (no --rrd) with warpgran.viz, rerun and matplotlib made
    unimportable; ``run --rrd`` and ``plot`` load warpgran.viz.cli when used."""
    res = _python("""
        import sys
        import warpgran.cli
        warpgran.cli.make_parser()
        assert not any(m.startswith("warpgran.viz") for m in sys.modules), "make_parser imported viz"
        for m in ("warpgran.viz", "rerun", "matplotlib"):
            sys.modules[m] = None  # as if absent: an import of it raises ImportError
        rc = warpgran.cli.main(["run", "demo", "--steps", "2", "--quiet"])
        assert rc == 0, rc
        print("ok")
    """, cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.split()[-1] == "ok", res.stderr
    res = _python("""
        import sys
        import warpgran.cli
        a = warpgran.cli.make_parser().parse_args(["run", "demo", "--rrd", "x.rrd", "--rrd-ev", "3"])
        assert (a.rrd, a.rrd_every) == ("x.rrd", 3) and "warpgran.viz.cli" in sys.modules
        a = warpgran.cli.make_parser().parse_args(["plot", "4", "--run", "r.h5"])
        assert a.func.__module__ == "warpgran.viz.cli" and a.run == ["r.h5"]
        print("ok")
    """, cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.split()[-1] == "ok", res.stderr


def test_help_of_viz_commands_and_of_run_lists_their_options(capsys):
    from warpgran import cli

    assert cli.main(["run", "--help"]) == 0
    assert "--rrd PATH" in capsys.readouterr().out
    for name, option in (("plot", "--study TABLE"), ("rrd", "--fit-theory")):
        assert cli.main([name, "--help"]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"usage: warpgran {name}") and option in out
    assert cli.main(["--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert cli.EXTENSIONS["plot"].help in out and cli.EXTENSIONS["rrd"].help in out


def test_study_finds_its_packaged_specs_by_name(tmp_path, capsys, monkeypatch):
    from warpgran import cli
    from warpgran.studies import sweep

    assert "tiny_cpu" in sweep.packaged_specs()
    assert sweep.resolve_spec("tiny_cpu") == ROOT / "studies/specs/tiny_cpu.toml"
    monkeypatch.chdir(tmp_path)
    assert cli.main(["study", "tiny_cpu", "--dry-run"]) == 0
    assert "tiny_cpu: 3 runs" in capsys.readouterr().out
    assert cli.main(["study", "no_such_spec", "--dry-run"]) == 2
    assert "packaged spec (one of" in capsys.readouterr().err
