#!/usr/bin/env python3
"""Write a sample NetCDF current file from an analytic field: a shim for
:mod:`apaa_jax.cli.make_current_file` (its docstring lists the options).

    python experiments/make_current_file.py --field eddies --out eddies.nc
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from apaa_jax.cli.make_current_file import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
