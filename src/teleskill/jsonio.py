"""JSON that is always valid: NaN and infinity become ``null`` (``json`` would write ``NaN``, which is not JSON)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def json_safe(v: Any) -> Any:
    """``v`` with non-finite floats as None, tuples as lists, Paths and numpy scalars as plain values."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if hasattr(v, "item") and callable(v.item):  # numpy scalar
        return json_safe(v.item())
    if isinstance(v, Path):
        return str(v)
    return v


def dumps(v: Any, **kw: Any) -> str:
    """:func:`json.dumps` of :func:`json_safe` ``(v)``; never writes NaN or Infinity."""
    return json.dumps(json_safe(v), allow_nan=False, **kw)
