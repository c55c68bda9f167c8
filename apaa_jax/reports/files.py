"""Writing report files: JSON through a temporary file, so a crash leaves no half file."""

from __future__ import annotations

import json
from pathlib import Path


def write_json(path, data) -> None:
    """Write ``data`` as indented JSON, through a temporary file so a crash leaves no half file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)
