"""The command line: a thin shell over the package, one module per command.

:mod:`~apaa_jax.cli.run` parses the command and dispatches to ``<command>_cmd.run_<command>``;
``python experiments/run.py`` (the documented entry point, a shim in the repository) and the
``apaa`` console script both call :func:`apaa_jax.cli.run.cli`. Nothing below this layer
imports it (docs/architecture.md).
"""
