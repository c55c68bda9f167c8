"""Adapters that plug the salvage environment into JAX RL libraries (docs/ecosystem.md).

- :mod:`apaa_jax.adapters.jaxmarl`: :class:`~apaa_jax.adapters.jaxmarl.AUVSalvageMARL`, a
  JaxMARL ``MultiAgentEnv`` with one agent per AUV (``auv_0 .. auv_{N-1}``).
- :mod:`apaa_jax.adapters.gymnax`: :class:`~apaa_jax.adapters.gymnax.AUVSalvageGymnax`, a
  gymnax ``Environment`` over the whole team (joint action, team reward).

Both need the optional ``ecosystem`` extra (``pip install 'apaa_jax[ecosystem]'``); this
package imports neither library until one of its modules is imported.
"""

from __future__ import annotations

import importlib


def require(module: str, package: str):
    """Import ``module`` (from the pip package ``package``) or raise a clear ImportError."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(
            f"apaa_jax.adapters needs the '{package}' package: install the 'ecosystem' extra "
            f"(pip install 'apaa_jax[ecosystem]') or pip install {package}"
        ) from err
