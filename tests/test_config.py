"""config: the YAML reader and the frozen-dataclass loader with dotted overrides."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from gatepose.config import load_config, read_yaml_mapping
from gatepose.errors import ConfigError, InputError


@dataclass(frozen=True)
class _Det:
    conf: float = 0.25
    imgsz: int | None = None

    def __post_init__(self):
        if not 0 <= self.conf <= 1:
            raise ValueError(f"conf must be in [0, 1], got {self.conf}")


@dataclass(frozen=True)
class _Pipe:
    detector: _Det = field(default_factory=_Det)
    mapper: str = "track"


def test_defaults_file_and_dotted_overrides(tmp_path):
    assert load_config(_Pipe) == _Pipe()
    p = tmp_path / "p.yaml"
    p.write_text("mapper: paper\ndetector:\n  imgsz: 224\n")
    cfg = load_config(_Pipe, p, **{"detector.conf": 0.4})
    assert cfg == _Pipe(_Det(conf=0.4, imgsz=224), "paper")
    assert load_config(_Pipe, p, mapper="track").mapper == "track"


@pytest.mark.parametrize("text, overrides, match", [
    ("mapper: paper\nmaper: x\n", {}, r"p.yaml: unknown field\(s\) maper of _Pipe"),
    ("detector:\n  confidence: 0.3\n", {}, r"p.yaml: detector: unknown field\(s\) confidence of _Det"),
    ("", {"detector.conf": 2.0}, r"p.yaml: detector: conf must be in \[0, 1\]"),
    ("", {"mapper.x": 1}, "override mapper.x: mapper is not a section of _Pipe"),
    ("- a\n- b\n", {}, "must be a mapping"),
    ("mapper: [\n", {}, r"p.yaml: line \d+: invalid YAML"),
])
def test_errors_name_the_file_and_field(tmp_path, text, overrides, match):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(_Pipe, p, **overrides)


def test_read_yaml_mapping(tmp_path):
    with pytest.raises(InputError, match="nope.yaml: dataset YAML not found"):
        read_yaml_mapping(tmp_path / "nope.yaml", "dataset YAML", InputError)
    (tmp_path / "e.yaml").write_text("")
    assert read_yaml_mapping(tmp_path / "e.yaml") == {}
    with pytest.raises(InputError, match="e.yaml: a dataset YAML must be a mapping"):
        read_yaml_mapping(tmp_path / "e.yaml", "dataset YAML", InputError, allow_empty=False)
