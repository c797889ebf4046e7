"""What every benchmark script shares: writing its figures as JSON (``--json FILE``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_json(path: str | None, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` as indented JSON, creating the folder; nothing when ``path`` is None."""
    if not path:
        return
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=1))
    print(f"wrote {path}")
