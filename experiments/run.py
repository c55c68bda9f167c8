#!/usr/bin/env python3
"""The documented entry point: ``python experiments/run.py COMMAND ...`` runs the package's
command line, :func:`apaa_jax.cli.run.cli` (the ``apaa`` console script is the same).

    python experiments/run.py                      # the main job: a short training run
    python experiments/run.py train --algo ddqn --scenario paper --episodes 5000 --seeds 5 --out DIR
    python experiments/run.py COMMAND --help       # every option of a command
"""

import sys
from pathlib import Path

# A clone used without `pip install`: the package is the folder beside this one.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from apaa_jax.cli.run import cli  # noqa: E402

if __name__ == "__main__":
    sys.exit(cli())
