"""Report tables, figures and files, written from results in memory.

- :mod:`~apaa_jax.reports.training`: one run's learning curves, ``summary.json`` statistics,
  APAA tables and greedy evaluation (``train``, ``eval``, ``sweep``);
- :mod:`~apaa_jax.reports.compare`: Tables 9-10, convergence and the optimality gap of
  several learners on one scenario (``compare``);
- :mod:`~apaa_jax.reports.generalize`: learners and allocators on held-out random scenarios
  (``generalize``);
- :mod:`~apaa_jax.reports.evaluate`: the table of several policies on the same scenarios
  (``evaluate``);
- :mod:`~apaa_jax.reports.apaa_tables`: the final TSM and APAM (the paper's Tables 1 and 2);
- :mod:`~apaa_jax.reports.plots`: trajectories (Fig. 10 style), learning curves, comparisons;
- :mod:`~apaa_jax.reports.text` and :mod:`~apaa_jax.reports.files`: one-line metric texts and
  JSON files.
"""
