"""The optional extras of ``pyproject.toml`` and the one error a missing one raises.

A feature that needs an optional package imports it through :func:`require`, at the moment
the feature is asked for and before anything is written. If the package is missing, the
error is a :class:`MissingExtra` (an ``ImportError``) whose message names the package, what
needed it, the extra that installs it and the pip commands: the same one line in the Python
API as on the command line. It sits in the model's unit, the lowest layer, so that every
layer can raise it; it imports nothing of the package.
"""

from __future__ import annotations

import importlib

EXTRAS = {
    "ocean": ("xarray>=2023.1", "h5netcdf>=1.1", "h5py>=3.8"),
    "ecosystem": ("jaxmarl>=0.2", "gymnax>=1.0"),
    "tensorboard": ("tensorboardX>=2.6",),
}
"""Extra -> its requirements, as ``pyproject.toml``'s ``optional-dependencies`` lists them
(a test keeps the two the same)."""


def install_hint(extra: str) -> str:
    """The pip commands that install ``extra``: from a clone, or its packages alone."""
    packages = " ".join(f'"{r}"' for r in EXTRAS[extra])
    return (f"install the '{extra}' extra: pip install -e \".[{extra}]\" in the apaa_jax "
            f"folder, or pip install {packages}")


class MissingExtra(ImportError):
    """An optional package is not installed. ``extra`` names the extra that installs it,
    ``name`` the missing package; the message says what needed it and how to install it."""

    def __init__(self, extra: str, package: str, needed_by: str, alternative: str = ""):
        self.extra = extra
        text = (f"{needed_by} needs the '{package}' package, which is not installed; "
                f"{install_hint(extra)}" + (f"; {alternative}" if alternative else ""))
        super().__init__(text, name=package)


def require(module: str, extra: str, needed_by: str, alternative: str = "",
            package: str | None = None):
    """Import ``module`` (of the extra ``extra``), or raise :class:`MissingExtra` naming
    ``package`` (default: the module's top-level package). The import's own traceback is
    left out: the message says it all."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtra(extra, package or module.split(".")[0], needed_by,
                           alternative) from None
