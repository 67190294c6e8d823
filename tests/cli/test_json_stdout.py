"""`--json` keeps stdout pure JSON even when Ultralytics logs (it writes to stdout)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

TINY_PT = Path(__file__).parents[1] / "data" / "tiny-pose.pt"


@pytest.mark.slow  # Ultralytics' validator in a subprocess (torch import) on the CPU
def test_val_json_stdout_is_only_json(tiny_dataset, tmp_path):
    cmd = [sys.executable, "-m", "gatepose.cli.main", "val", "--model", str(TINY_PT),
           "--data", str(tiny_dataset.yaml_path), "--imgsz", "128", "--out", str(tmp_path / "v"),
           "--refine", "none", "--json"]  # unrefined: the headline is Ultralytics' own validator
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout)  # fails if any log line leaked into stdout
    assert result["headline_source"] == "ultralytics"
    assert "Ultralytics" in proc.stderr  # its log went to stderr instead
