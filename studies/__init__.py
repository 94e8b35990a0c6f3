"""Studies built on warpgran: sweeps of chute flows and their analyses (installed with the package).

* :mod:`warpgran.studies.sweep` - ``warpgran study SPEC.toml``: a TOML spec of h, theta, d, seeds, material and
  durations -> runs packed into batches -> a local or Dask executor -> results per run, resumable.
* :mod:`warpgran.studies.serial_runner` - the reference batch runner (each scene of a batch run alone).
* :mod:`warpgran.studies.t1_analysis` - T1 per run, the collapse on Eq. (13), the power-law fit, Fig. 6, the table.

The other modules here (``chute_targets.py``, ``speed_accuracy.py``, ``t1_3d.py``, ``paper_flow.py``) are scripts.
"""
