"""Adapters that plug the salvage environment into JAX RL libraries (docs/ecosystem.md).

- :mod:`apaa_jax.adapters.jaxmarl`: :class:`~apaa_jax.adapters.jaxmarl.AUVSalvageMARL`, a
  JaxMARL ``MultiAgentEnv`` with one agent per AUV (``auv_0 .. auv_{N-1}``).
- :mod:`apaa_jax.adapters.gymnax`: :class:`~apaa_jax.adapters.gymnax.AUVSalvageGymnax`, a
  gymnax ``Environment`` over the whole team (joint action, team reward).

Both need the optional ``ecosystem`` extra (``pip install -e ".[ecosystem]"`` in a clone);
this package imports neither library until one of its modules is imported, and a missing one
raises :class:`~apaa_jax.env.extras.MissingExtra` (an ``ImportError``) naming the extra.
"""

from __future__ import annotations

from apaa_jax.env import extras


def require(module: str, package: str):
    """Import ``module`` (from the pip package ``package``) or raise
    :class:`~apaa_jax.env.extras.MissingExtra` naming the ``ecosystem`` extra."""
    return extras.require(module, "ecosystem", "apaa_jax.adapters", package=package)
