"""Training and validation never reach the network (fonts, hub, telemetry, PyPI)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from tests.train.conftest import NetworkAttempt


def test_guard_catches_connections(no_network):
    """The guard itself: remote connects and lookups are caught, loopback is allowed."""
    with pytest.raises(NetworkAttempt):
        socket.create_connection(("192.0.2.1", 80), timeout=0.1)
    with pytest.raises(NetworkAttempt):
        socket.getaddrinfo("github.com", 443)
    s = socket.socket()
    with pytest.raises(NetworkAttempt):
        s.connect(("198.51.100.7", 443))
    s.close()
    assert len(no_network) == 3
    no_network.clear()
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    c = socket.create_connection(srv.getsockname(), timeout=1)  # loopback is fine
    c.close()
    srv.close()


@pytest.mark.slow  # trains or exports a network on the CPU
def test_train_and_val_offline(tiny_dataset, tmp_path, no_network):
    from gatepose.app.val import validate_model as validate
    from gatepose.train.config import CurriculumConfig, StageConfig, default_curriculum
    from gatepose.train.config import TrainRun
    from gatepose.train.curriculum import train_curriculum
    from gatepose.train.offline import prepare_offline

    folder = prepare_offline(tmp_path / ".yolo")
    import ultralytics.utils as uu
    from ultralytics.utils.checks import check_font

    # Ultralytics' font check would go to github.com for a font it cannot find ...
    assert check_font("GateposeMissingFont.ttf") is None
    assert no_network and all("github" in str(a[0]) or "ultralytics" in str(a[0])
                              for a in no_network)
    no_network.clear()
    # ... but finds the TTFs we placed for the names it asks for.
    for name in ("Arial.ttf", "Arial.Unicode.ttf"):
        assert Path(check_font(name)).is_file()
        assert (folder / name).is_file()
    assert uu.SETTINGS["sync"] is False and not uu.ONLINE
    assert not str(Path(uu.USER_CONFIG_DIR).resolve()).startswith(str(Path.home() / ".config"))

    base = default_curriculum()
    cfg = CurriculumConfig(stages=base.stages, straight=StageConfig("s", 0.025, 1, 0.002),
                           common={**base.common, "plots": True}, batch=4, imgsz=64)
    res = train_curriculum(cfg, TrainRun(data=tiny_dataset.yaml_path, out_dir=tmp_path / "run",
                                         device="cpu", straight=True))
    assert res.best.is_file()
    assert (tmp_path / "run" / "s" / "results.png").is_file()  # plots (fonts) work offline
    from gatepose.runtime.config import load_pipeline_config

    raw = load_pipeline_config(**{"refine.mode": "none"})  # the network's corners: Ultralytics' headline
    val = validate(res.best, tiny_dataset.yaml_path, raw, sigmas=0.025, out_dir=tmp_path / "val")
    assert val.headline_source == "ultralytics" and val.n_images == 4
    assert set(val.per_flight) == {"flight-06a-ellipse"}
