"""What the command's modules share (``warpgran.cli``, ``warpgran.workflow``, ``warpgran.export``): the one-line
error, ``SECTION.KEY=VALUE`` overrides, the scene of a command (``_load_scene``, ``scene_path``: the input no output
may overwrite), the memory check before a run or a preparation (``_check_memory``, exit 5), and the solver's options
from flags and environment variables (with cli.py, the only place where warpgran reads the environment). Imports
no command module, so that none imports another back.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _err(msg: str, code: int = 2) -> int:
    """Print ``warpgran: msg`` to stderr and return the exit status ``code`` (2: invalid input)."""
    print(f"warpgran: {msg}", file=sys.stderr)
    return code


def _done(msg: str) -> int:
    """Print ``warpgran: msg`` (what a command wrote) to stderr and return 0: the subcommands' handlers in the
    library's modules (export, prepare) report through here, so that only the command line prints."""
    print(f"warpgran: {msg}", file=sys.stderr)
    return 0


# the environment variables of the solver's options, read by the command line only (``solver_options``)
SOLVER_ENVIRONMENT = ("WARPGRAN_SCHEME", "WARPGRAN_CELL_LIST", "WARPGRAN_GRAPH", "WARPGRAN_FUSED")


def exit_epilog(codes: dict) -> str:
    """The "exit status:" block of a command's --help from its {status: meaning} table."""
    import textwrap

    return "exit status:\n" + "\n".join(textwrap.fill(v, 100, initial_indent=f"  {k:>3}  ", subsequent_indent=" " * 7)
                                         for k, v in codes.items())


def add_solver_arguments(parser) -> None:
    """The solver's options (``warpgran.solver.SolverOptions``) as flags of a subcommand."""
    from .solver import SCHEMES

    g = parser.add_argument_group("solver (speed, not physics)")
    g.add_argument("--scheme", choices=SCHEMES, help="how a step is split into kernels (default two_pass; "
                                                     "environment WARPGRAN_SCHEME)")
    g.add_argument("--cell-list", action=argparse.BooleanOptionalAction, default=None,
                   help="neighbour search by the counting-sort cell list, or (--no-cell-list) Warp's hash grid "
                        "(default: by size; environment WARPGRAN_CELL_LIST=1|0)")
    g.add_argument("--no-graph", action="store_true",
                   help="launch kernels one by one instead of a captured graph (debugging; WARPGRAN_GRAPH=0)")
    g.add_argument("--sort-every", type=int, default=None, metavar="STEPS",
                   help="sort the grains in space every STEPS steps (memory locality of large systems; the "
                        "results agree to round-off with an unsorted run; 0: off, the default)")


def _env_switch(env, name: str, meaning: str) -> bool | None:
    """A 0/1 environment variable as a bool (None when unset); ValueError naming it otherwise."""
    value = env.get(name)
    if value in (None, ""):
        return None
    if value not in ("0", "1"):
        raise ValueError(f"{name}={value!r}: expected 1 ({meaning}) or 0 (unset it for the default)")
    return value == "1"


def solver_options(args=None, environ=None):
    """The ``SolverOptions`` of a command: the flags of ``add_solver_arguments`` over the environment variables
    (``SOLVER_ENVIRONMENT``) WARPGRAN_SCHEME (two_pass|fused|per_contact), WARPGRAN_FUSED=1 (the old name of
    scheme fused), WARPGRAN_CELL_LIST=1|0, WARPGRAN_GRAPH=1|0. They are read here only: the library takes
    options, not the environment. ValueError naming the variable on a bad value."""
    from .solver import SCHEMES, SolverOptions
    from .sorter import check_sort_every

    env = os.environ if environ is None else environ
    scheme = env.get("WARPGRAN_SCHEME") or None
    if scheme is not None and scheme not in SCHEMES:
        raise ValueError(f"WARPGRAN_SCHEME={scheme!r}: expected one of {', '.join(SCHEMES)} (or --scheme)")
    if scheme is None and _env_switch(env, "WARPGRAN_FUSED", "scheme fused"):
        scheme = "fused"
    cell_list = _env_switch(env, "WARPGRAN_CELL_LIST", "the cell list; 0: Warp's hash grid")
    use_graph = _env_switch(env, "WARPGRAN_GRAPH", "captured graphs; 0: kernels one by one") is not False
    if args is not None:
        scheme = getattr(args, "scheme", None) or scheme
        if getattr(args, "cell_list", None) is not None:
            cell_list = bool(args.cell_list)
        if getattr(args, "no_graph", False):
            use_graph = False
    sort_every = getattr(args, "sort_every", None) if args is not None else None
    if sort_every is not None:
        check_sort_every(sort_every, name="--sort-every")
    return SolverOptions(scheme=scheme, cell_list=cell_list, use_graph=use_graph, sort_every=sort_every or 0)


def parse_overrides(items) -> dict:
    """``["material.youngs_modulus=1e8", 'scene.precision="mixed"']`` -> ``{"material": {...}, "scene": {...}}``;
    values are TOML (a bare word is taken as a string)."""
    import tomllib

    out: dict = {}
    for item in items:
        key, eq, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not eq or not dot or not section or not name:
            raise ValueError(f"{item!r}: expected SECTION.KEY=VALUE")
        try:
            v = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            v = value.strip()
        out.setdefault(section, {})[name] = v
    return out


def scene_path(arg) -> Path:
    """The file of a scene argument (a path, or a packaged scene name): an input no output may overwrite."""
    from . import scene as sc

    try:
        return sc.resolve(arg)
    except sc.SceneError:
        return Path(arg)


def _load_scene(args):
    """The scene with its --set overrides; raises SceneError / ValueError (one line)."""
    from . import scene as sc
    from .build import check_buildable

    scene = sc.load(args.scene)
    if args.set:
        try:
            over = parse_overrides(args.set)
        except ValueError as e:
            raise ValueError(f"--set: {e}") from None
        scene = scene.replace(**over)
    check_buildable(scene)
    return scene


def _check_memory(scene, device: str) -> tuple[int, int | None]:
    """(bytes needed, bytes available); raises MemoryError (one line) if the run cannot fit."""
    from .build import available_memory, memory_estimate

    need, free = memory_estimate(scene), available_memory(device)
    if free is not None and need > free:
        raise MemoryError(f"the run needs about {need / 1e9:.3g} GB of memory on {device}, {free / 1e9:.3g} GB "
                          f"are available: make the scene smaller (packing.height, box.length)")
    return need, free
