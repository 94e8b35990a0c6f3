"""Visualisation of warpgran runs: Rerun recordings and the paper's figures.

* :mod:`warpgran.viz.rerun_writer` - :class:`RerunWriter`, a Simulation writer that records the run to a
  Rerun ``.rrd`` file while it goes (grains shaded by contact stress as in Fig. 1 of Parez et al.
  2016, velocity vectors, the Eq. (11) envelope, profiles and time series); :func:`rrd_from_run`
  (the same recording from an HDF5 run file, with its ``/profiles``); :func:`read_rrd` (read a
  recording back into numpy) and :func:`render_png` (a headless screenshot with the ``rerun``
  viewer binary).  Needs ``rerun-sdk`` (the ``viz`` extra), imported on first use only.
* :mod:`warpgran.viz.figures` - Figs. 2-6 of the paper as matplotlib figures (PNG, Agg backend) from run
  files holding ``/profiles`` (and study tables for Fig. 6).  Needs ``matplotlib``.
* :mod:`warpgran.viz.cli` - ``warpgran plot`` / ``warpgran rrd`` and the ``--rrd`` options of ``warpgran run``.

Importing :mod:`warpgran.viz` imports neither rerun nor matplotlib (nor warp).
"""

from __future__ import annotations

__all__ = [
    "VizError",
    "RerunWriter",
    "rrd_from_run",
    "read_rrd",
    "render_png",
    "RendererUnavailable",
    "load_run",
    "RenderFailed",
    "fig2_solid_fraction",
    "fig3_stress",
    "fig4_velocity_profiles",
    "fig5_velocity_time",
    "fig6_t1",
    "make_figure",
]

_WHERE = {
    "RerunWriter": "rerun_writer",
    "rrd_from_run": "rerun_writer",
    "read_rrd": "rerun_writer",
    "render_png": "rerun_writer",
    "RendererUnavailable": "rerun_writer",
    "RenderFailed": "rerun_writer",
    "VizError": "figures",
    "load_run": "figures",
    "fig2_solid_fraction": "figures",
    "fig3_stress": "figures",
    "fig4_velocity_profiles": "figures",
    "fig5_velocity_time": "figures",
    "fig6_t1": "figures",
    "make_figure": "figures",
}


def __getattr__(name):
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(name)
