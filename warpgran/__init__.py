"""warpgran: granular-flow DEM in NVIDIA Warp, with the continuum theory it is compared against.

Data flow: scene (TOML -> validated :class:`~warpgran.scene.Scene`) -> build (packing, base)
-> :class:`~warpgran.model.Model` / :class:`~warpgran.model.State` (device arrays)
-> :class:`~warpgran.solver.Solver` (neighbours -> forces -> integrate) -> writers (HDF5).
"""

__version__ = "0.1.0"

# The repository keeps viz/ and studies/ as top-level folders beside warpgran/; an install puts them inside the
# package as warpgran.viz and warpgran.studies (pyproject.toml: package-dir). In a source checkout that is only on
# sys.path (PYTHONPATH=repo, `python -m warpgran.cli` from its root, not installed) this finder gives the two names
# the same folders, so that one set of imports works everywhere. It answers for those two names only, and only
# when this warpgran/ has no viz/ or studies/ of its own (an installed package has them: no finder).
SOURCE_TREE_PARTS = ("viz", "studies")


class _SourceTreeFinder:
    """``warpgran.viz`` -> ``<checkout>/viz``, ``warpgran.studies`` -> ``<checkout>/studies`` (a meta path finder)."""

    def __init__(self, parts: dict):
        self.parts = parts  # module name -> folder

    def find_spec(self, fullname, path=None, target=None):
        folder = self.parts.get(fullname)
        if folder is None:
            return None
        import importlib.util
        import os

        return importlib.util.spec_from_file_location(fullname, os.path.join(folder, "__init__.py"),
                                                      submodule_search_locations=[folder])


def _install_source_tree_finder() -> None:
    import os
    import sys

    here = os.path.dirname(os.path.abspath(__file__))
    parts = {f"{__name__}.{n}": os.path.join(os.path.dirname(here), n) for n in SOURCE_TREE_PARTS
             if not os.path.exists(os.path.join(here, n))
             and os.path.isfile(os.path.join(os.path.dirname(here), n, "__init__.py"))}
    if parts and not any(type(f).__name__ == "_SourceTreeFinder" for f in sys.meta_path):  # once (reloads too)
        sys.meta_path.insert(0, _SourceTreeFinder(parts))  # before an editable install's finder: this tree's


_install_source_tree_finder()

from . import scene  # noqa: E402  (no warp import)


def __getattr__(name):
    # lazy: importing warpgran (e.g. for warpgran.theory or scene validation) does not initialise Warp
    if name == "Simulation":
        from .simulation import Simulation

        return Simulation
    if name == "SimulationError":
        from .solver import SimulationError

        return SimulationError
    if name == "SolverOptions":
        from .solver import SolverOptions

        return SolverOptions
    raise AttributeError(name)
