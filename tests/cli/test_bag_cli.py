"""``gatepose bag export|process|info`` through the CLI entry point."""

from __future__ import annotations

import json

import pytest

from gatepose.cli.main import main
from gatepose.ros import bags


@pytest.fixture(scope="module")
def small_flight(tmp_path_factory):
    from tests.factories import make_flight_dir

    return make_flight_dir(tmp_path_factory.mktemp("cli_flight"), n_frames=6, with_images=True)


def test_export_info_json(small_flight, tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bag", "export", str(small_flight), "--out", str(out), "--format", "sqlite3",
                 "--compressed", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["storage"] == "sqlite3" and res["n_images"] == 6 and res["compressed"] is True
    assert res["topics"][bags.TOPICS["compressed_image"]] == 6
    assert list(out.glob("*.db3")) and (out / "metadata.yaml").exists()
    assert main(["bag", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["topics"]["/drone/pose"] == {"type": "geometry_msgs/msg/PoseStamped", "messages": 6}


def test_process_errors_are_one_line(small_flight, tmp_path, capsys):
    bag = tmp_path / "b.mcap"
    assert main(["bag", "export", str(small_flight), "--out", str(bag)]) == 0
    capsys.readouterr()
    rc = main(["bag", "process", str(bag), "--model", "m.onnx", "--out", str(tmp_path / "o.mcap"),
               "--pose-topic", "/odom"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "no topic '/odom'" in err and "/drone/pose (geometry_msgs/msg/PoseStamped, 6 msgs)" in err
    rc = main(["bag", "process", str(bag), "--model", str(tmp_path / "m.onnx"), "--out", str(tmp_path / "o.mcap")])
    assert rc == 2 and "model file not found" in capsys.readouterr().err
    assert main(["bag", "export", str(small_flight), "--out", str(bag)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["bag", "info", str(tmp_path / "none.mcap")]) == 2
    assert not (tmp_path / "o.mcap").exists()
