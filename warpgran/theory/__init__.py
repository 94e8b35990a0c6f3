"""Continuum theory of unsteady chute flows: Parez, Aharonov & Toussaint, PRE 93, 042902 (2016).

Pure numpy/scipy (no warp).  Submodules:

* :mod:`warpgran.theory.solution` - the Bessel-series solution, Eqs. (9)-(15), Table I.
* :mod:`warpgran.theory.fit` - inverse problem: T1 (and beta, theta_r) from v(y, t).
* :mod:`warpgran.theory.fd` - independent finite-volume solution of Eq. (1) with Eq. (5).
* :mod:`warpgran.theory.cli` - the ``warpgran theory`` subcommand (imported on demand).
"""

from .fd import FDResult, solve_fd
from .fit import (ExponentialFit, ExponentialFreeFit, T1Fit, fit_exponential_t1, fit_exponential_t1_free,
                  fit_exponential_t1_per_depth, fit_t1)
from .solution import (
    FlowParams,
    Solution,
    b_star,
    deceleration,
    kappa,
    mode_weights,
    solve,
    steady_velocity,
    t1,
    t1_prefactor,
    table_one,
    time_constants,
    velocity_first_order,
)

__all__ = [
    "FlowParams",
    "Solution",
    "solve",
    "kappa",
    "time_constants",
    "t1",
    "t1_prefactor",
    "b_star",
    "deceleration",
    "steady_velocity",
    "mode_weights",
    "table_one",
    "velocity_first_order",
    "fit_t1",
    "fit_exponential_t1",
    "fit_exponential_t1_per_depth",
    "fit_exponential_t1_free",
    "T1Fit",
    "ExponentialFit",
    "ExponentialFreeFit",
    "solve_fd",
    "FDResult",
]
