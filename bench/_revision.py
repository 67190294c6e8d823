"""Modules of the package as another git revision has them, importable beside the checkout's
(benchmarks time this checkout against e.g. ``main``)."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def modules_at(rev: str, modules: dict[str, str], rewrite: dict[str, str] | None = None) -> dict:
    """``{name: module}``: each ``src/gatepose/<path>`` of ``modules`` ({name: path}) at git
    revision ``rev``, written as ``_baseline_<name>.py`` into a fresh folder on ``sys.path``
    and imported in the given order; ``rewrite`` replaces import lines (e.g. so the baseline
    pose module imports the baseline camera)."""
    folder = Path(tempfile.mkdtemp(prefix="bench-baseline-"))
    for name, path in modules.items():
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:src/gatepose/{path}"], check=True,
                             capture_output=True, text=True).stdout
        for old, new in (rewrite or {}).items():
            src = src.replace(old, new)
        (folder / f"_baseline_{name}.py").write_text(src)
    sys.path.insert(0, str(folder))
    return {name: importlib.import_module(f"_baseline_{name}") for name in modules}
