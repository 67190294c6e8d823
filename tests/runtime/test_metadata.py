"""runtime.metadata: where the shipped models are found (package data, $GATEPOSE_MODEL_DIR)."""

from __future__ import annotations

import pytest

from gatepose.errors import InputError
from gatepose.runtime.metadata import (CROP_MODEL, DETECTOR_MODEL, MODEL_DIR_ENV, PACKAGE_MODEL_DIR,
                                       model_search_path, shipped_model)


def test_shipped_models_are_package_data(monkeypatch):
    monkeypatch.delenv(MODEL_DIR_ENV, raising=False)
    assert PACKAGE_MODEL_DIR.parent.name == "data" and PACKAGE_MODEL_DIR.parents[1].name == "gatepose"
    assert model_search_path() == [PACKAGE_MODEL_DIR]
    for name in (CROP_MODEL, DETECTOR_MODEL):
        path = shipped_model(name)
        assert path.is_file() and path.with_name(path.name + ".json").is_file()


def test_env_folders_come_first(monkeypatch, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    b.mkdir()
    (b / CROP_MODEL).write_bytes(b"x")
    monkeypatch.setenv(MODEL_DIR_ENV, f"{a}:{b}")
    assert model_search_path() == [a, b, PACKAGE_MODEL_DIR]
    assert shipped_model(CROP_MODEL) == b / CROP_MODEL
    assert shipped_model(DETECTOR_MODEL) == PACKAGE_MODEL_DIR / DETECTOR_MODEL  # falls through


def test_a_missing_model_names_every_folder_tried(monkeypatch, tmp_path):
    monkeypatch.setenv(MODEL_DIR_ENV, str(tmp_path))
    with pytest.raises(InputError, match=f"nope.onnx.*{tmp_path}.*{MODEL_DIR_ENV}"):
        shipped_model("nope.onnx")
