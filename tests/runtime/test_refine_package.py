"""gatepose.runtime.refine as a package: its public names, and the old flat modules that
re-export them for one release."""

from __future__ import annotations

import importlib

import pytest

import gatepose.runtime.refine as refine


def test_the_package_re_exports_its_modules_public_names():
    for mod in ("modes", "edge", "crop", "complete", "pose"):
        sub = importlib.import_module(f"gatepose.runtime.refine.{mod}")
        for name in sub.__all__:
            assert getattr(refine, name) is getattr(sub, name), (mod, name)
            assert name in refine.__all__
    assert refine.REFINE_MODES == ("none", "edge", "crop", "crop+edge")


@pytest.mark.parametrize("old, new", [
    ("gatepose.runtime.refiners", "gatepose.runtime.refine.modes"),
    ("gatepose.runtime.refine_crop", "gatepose.runtime.refine.crop"),
    ("gatepose.runtime.refine_pose", "gatepose.runtime.refine.pose"),
    ("gatepose.runtime.complete", "gatepose.runtime.refine.complete"),
])
def test_deprecated_paths_are_the_same_objects(old, new):
    o, n = importlib.import_module(old), importlib.import_module(new)
    assert sorted(o.__all__) == sorted(n.__all__)
    for name in n.__all__:
        assert getattr(o, name) is getattr(n, name)


def test_top_level_refine_corners_is_the_edge_fit():
    import gatepose

    assert gatepose.refine_corners is refine.edge.refine_corners
