"""make demo installs only what the demo needs, and says what each step installs (dry runs)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


def _dry(target: str, venv: Path, path_env: str | None = None) -> list[str]:
    env = None
    if path_env is not None:
        import os

        env = {**os.environ, "PATH": path_env}
    out = subprocess.run(["make", "-n", "--no-print-directory", "-C", str(ROOT), f"VENV={venv}", target], capture_output=True,
                         text=True, check=True, env=env)
    return out.stdout.splitlines()


def test_demo_on_a_fresh_clone_installs_runtime_and_synth_only(tmp_path):
    lines = _dry("demo", tmp_path / "venv")
    installs = [ln for ln in lines if "pip install" in ln and "-e" in ln]
    assert installs == [f'{tmp_path / "venv"}/bin/pip install -q -e ".[synth]"']
    assert not any("[all]" in ln or "torch" in ln for ln in lines if "pip" in ln)
    says = [ln for ln in lines if "[gatepose]" in ln]
    assert lines[0].startswith("echo") and "[gatepose] creating" in lines[0]  # a word from the first second
    assert any("750 MB" in ln for ln in says) and lines[-1].endswith("bin/gatepose demo")


def test_test_target_installs_everything_from_the_configured_index(tmp_path):
    # no extra index: the machines this runs on reach the package registries only
    lines = _dry("test", tmp_path / "venv")
    full = [ln for ln in lines if '".[all]"' in ln]
    assert len(full) == 1 and "--extra-index-url" not in full[0] and "--index-url" not in full[0]
    assert any("[gatepose]" in ln and "torch" in ln for ln in lines)


def test_test_fast_leaves_out_the_slow_tests_and_test_runs_them(tmp_path):
    fast = [ln for ln in _dry("test-fast", tmp_path / "venv") if "-m pytest" in ln]
    full = [ln for ln in _dry("test", tmp_path / "venv") if "-m pytest" in ln]
    assert len(fast) == 1 and fast[0].endswith('-m "not slow"')
    assert len(full) == 1 and "not slow" not in full[0] and full[0].endswith("-m pytest -q -n 2 --dist loadfile")
    markers = __import__("tomllib").loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert any(m.startswith("slow:") for m in markers["markers"])  # registered: no unknown-marker warning
