"""warpgran: granular-flow DEM in NVIDIA Warp, with the continuum theory it is compared against.

Data flow: scene (TOML -> validated :class:`~warpgran.scene.Scene`) -> build (packing, base)
-> :class:`~warpgran.model.Model` / :class:`~warpgran.model.State` (device arrays)
-> :class:`~warpgran.solver.Solver` (neighbours -> forces -> integrate) -> writers (HDF5).
"""

__version__ = "0.1.0"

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
