"""Fixtures of the interoperability tests: TII's own scripts in a throwaway venv, and a
small simulated dataset laid out as their README says (``scripts/`` beside ``data/``).

The venv is built once from the scripts' pinned ``requirements.txt`` and cached outside
the repository (``$GATEPOSE_TII_VENV`` or ``~/.cache/gatepose-tii-venv``), keyed by the
requirements' hash; a file lock makes parallel test workers share one build. When
``../shared/tools/tii-scripts`` is absent or the venv cannot be built, the tests skip and
say why.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TII_SCRIPTS = REPO.parent / "shared" / "tools" / "tii-scripts"
VENV = Path(os.environ.get("GATEPOSE_TII_VENV", Path.home() / ".cache" / "gatepose-tii-venv"))
BUILD_TIMEOUT_S = 900


def _base_python() -> str | None:
    """A Python the pinned wheels exist for (numpy 1.24.4: CPython <= 3.11)."""
    if sys.version_info < (3, 12):
        return sys.executable
    for name in ("python3.11", "python3.10", "python3.9"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _build(req: Path, stamp: str) -> str | None:
    """Build the venv at VENV; returns None, or why it could not be built."""
    base = _base_python()
    if base is None:
        return "no CPython <= 3.11 for TII's pinned numpy 1.24.4"
    tmp = VENV.with_name(VENV.name + f".building-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        subprocess.run([base, "-m", "venv", str(tmp)], check=True, capture_output=True, timeout=120)
        r = subprocess.run([str(tmp / "bin" / "python"), "-m", "pip", "install", "-q", "-r", str(req)],
                           capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    except (subprocess.SubprocessError, OSError) as e:
        shutil.rmtree(tmp, ignore_errors=True)
        return f"venv build failed: {e}"
    if r.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        tail = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("WARNING: Location")]
        return f"pip install -r {req.name} failed: {(tail or ['?'])[-1][:200]}"
    shutil.rmtree(VENV, ignore_errors=True)
    tmp.rename(VENV)
    (VENV / ".gatepose-stamp").write_text(stamp)
    return None


@pytest.fixture(scope="session")
def tii_python() -> Path:
    """The venv's python with TII's pinned requirements (built on first use, then cached)."""
    import fcntl

    req = TII_SCRIPTS / "requirements.txt"
    if not req.is_file():
        pytest.skip(f"{TII_SCRIPTS} absent: TII's scripts are not beside the repository (../shared/tools)")
    stamp = hashlib.sha256(req.read_bytes()).hexdigest()
    VENV.parent.mkdir(parents=True, exist_ok=True)
    with open(VENV.parent / f".{VENV.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # parallel workers: one builds, the others wait and reuse
        ok = (VENV / ".gatepose-stamp").is_file() and (VENV / ".gatepose-stamp").read_text() == stamp
        why = None if ok else _build(req, stamp)
    if why:
        pytest.skip(f"TII's scripts cannot run: {why}")
    return VENV / "bin" / "python"


def run_script(python: Path, workspace: Path, args: list[str], shim_out: Path | None = None,
               env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    """Run one of TII's scripts unchanged from ``workspace/scripts`` (its README's convention),
    headless (``plt.show()`` saves PNGs to ``shim_out``)."""
    e = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(workspace), "OMP_NUM_THREADS": "1",
         "MPLBACKEND": "Agg", "PYTHONPATH": str(TII_SCRIPTS / "headless"),
         "SHIM_OUT": str(shim_out or workspace), **(env or {})}
    return subprocess.run([str(python), *args], cwd=workspace / "scripts", env=e, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="session")
def tii_workspace(tmp_path_factory) -> Path:
    """``scripts/`` (TII's, copied unchanged) and ``data/autonomous/`` with two simulated
    ellipse flights: flight-01a rendered (6 frames, gates in view), flight-02a CSVs and
    labels only (another seed, for the pairwise DTW)."""
    if not TII_SCRIPTS.is_dir():
        pytest.skip(f"{TII_SCRIPTS} absent: TII's scripts are not beside the repository (../shared/tools)")
    from gatepose.synth.flight import FlightErrors, FlightSimConfig, simulate_flight

    ws = tmp_path_factory.mktemp("tii")
    shutil.copytree(TII_SCRIPTS, ws / "scripts", ignore=shutil.ignore_patterns("__pycache__"))
    data = ws / "data" / "autonomous"
    base = dict(trajectory="ellipse", lighting="medium", blur="normal", speed_scale=0.3, start_s=5.0,
                progress=False, errors=FlightErrors())
    simulate_flight(data, FlightSimConfig(**base, duration_s=0.05, seed=3, name="flight-01a-ellipse"))
    simulate_flight(data, FlightSimConfig(**base, duration_s=0.3, seed=4, name="flight-02a-ellipse", render=False))
    return ws
