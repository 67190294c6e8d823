"""JSON of result objects: one sanitiser and one atomic writer for every JSON the package writes.

:func:`to_jsonable` turns result objects (``to_dict()``, dataclasses), numpy arrays and
scalars, paths and non-finite floats (``None``: JSON has no NaN) into plain JSON values;
:func:`write_json` writes them through :mod:`gatepose.atomic`; :func:`read_json` reads a
JSON input file, a missing or malformed one an InputError naming it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from gatepose.atomic import atomic_write_text
from gatepose.errors import InputError

__all__ = ["read_json", "to_jsonable", "write_json"]


def to_jsonable(obj: Any) -> Any:
    """``obj`` as JSON-ready values: ``to_dict()`` / dataclass fields (not ``_private``),
    dict keys as strings, tuples as lists, numpy as Python, paths as strings, NaN/inf as None."""
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return to_jsonable(obj.to_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if not f.name.startswith("_")}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    """Write :func:`to_jsonable` of ``obj`` to ``path`` atomically (with a final newline)."""
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=indent) + "\n")


def read_json(path: str | os.PathLike, *, missing: str, invalid: str) -> Any:
    """The JSON document in the file ``path``; InputError ``"{path}: {missing}"`` when there
    is no such file and ``"{path}: {invalid} ({reason})"`` when it is not UTF-8 JSON."""
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError):
        raise InputError(f"{p}: {missing}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{p}: {invalid} ({e})") from None
