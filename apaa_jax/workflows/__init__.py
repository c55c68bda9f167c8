"""Workflows: what runs training or evaluation processes and writes their reports.

- :mod:`~apaa_jax.workflows.train`: ``train_and_report``, one run and its reports;
- :mod:`~apaa_jax.workflows.sweep`: seed sweeps over worker processes or ``jax.distributed``;
- :mod:`~apaa_jax.workflows.reproduce`: re-running a recorded run and comparing its bits;
- :mod:`~apaa_jax.workflows.snapshot`: a run's state after its first episodes, replayed.

This layer sits above :mod:`apaa_jax.reports` (docs/architecture.md).
"""
