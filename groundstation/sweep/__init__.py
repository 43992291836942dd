"""``gs sweep``: many in-process closed loops, scheduled by Dask, with their statistics.

* :mod:`~groundstation.sweep.spec`: the sweep file (TOML): axes, fixed settings,
  grid or random draws; validated before anything runs.
* :mod:`~groundstation.sweep.runs`: one run's settings and the pure functions that fly
  them (one run, one batch) with :func:`groundstation.evaluation.closed_loop.run_closed_loop`.
* :mod:`~groundstation.sweep.store`: the results folder: one Parquet part per batch,
  written atomically, read back for resuming and reporting.
* :mod:`~groundstation.sweep.engine`: batching, the Dask cluster, retries, resume.
* :mod:`~groundstation.sweep.statistics`: per-group statistics and paired comparisons.
* :mod:`~groundstation.sweep.plots`: box plots and heat maps (matplotlib, Agg).
"""
