"""The engine's layout rules (issue 15), checked on the source: only the command line prints or reads the
environment, kernels take a few named bundles instead of long argument lists, and no function grows past what a
reader can hold. Each test names the offending file and line."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "warpgran"
CLI = {"cli.py", "cli_common.py"}  # the command line; warpgran/theory/cli.py is the `warpgran theory` subcommand
MAX_KERNEL_PARAMETERS = 12
MAX_FUNCTION_LINES = 150


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        yield path, ast.parse(path.read_text(), filename=str(path))


def _is_cli(path: Path) -> bool:
    return path.name in CLI or path.relative_to(PACKAGE).as_posix() == "theory/cli.py"


def _where(path: Path, node) -> str:
    return f"{path.relative_to(PACKAGE.parent)}:{node.lineno}"


def test_the_library_prints_only_in_the_command_line():
    found = [_where(p, n) for p, tree in _modules() if not _is_cli(p) for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert not found, f"print() outside the command line (report through a progress callback or cli_common): {found}"


def test_only_the_command_line_reads_the_environment():
    found = []
    for p, tree in _modules():
        if _is_cli(p):
            continue
        for n in ast.walk(tree):
            if isinstance(n, ast.Attribute) and n.attr in ("environ", "getenv") and \
                    isinstance(n.value, ast.Name) and n.value.id == "os":
                found.append(_where(p, n))
    assert not found, f"os.environ / os.getenv outside the command line (make it an option): {found}"


def _is_kernel(fn) -> bool:
    for d in fn.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == "kernel":
            return True
    return False


def test_no_kernel_takes_more_than_twelve_parameters():
    kernels, long = 0, []
    for p, tree in _modules():
        for n in ast.walk(tree):
            if isinstance(n, ast.FunctionDef) and _is_kernel(n):
                kernels += 1
                count = len(n.args.args) + len(n.args.kwonlyargs)
                if count > MAX_KERNEL_PARAMETERS:
                    long.append(f"{_where(p, n)} {n.name} ({count})")
    assert kernels >= 20  # the scan finds the kernels (defined inside factories too): not vacuous
    assert not long, f"kernels over {MAX_KERNEL_PARAMETERS} parameters (bundle arrays in a wp.struct): {long}"


def test_no_function_in_the_package_is_longer_than_150_lines():
    long = [f"{_where(p, n)} {n.name} ({n.end_lineno - n.lineno + 1} lines)" for p, tree in _modules()
            for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines (split them by job): {long}"
