"""atomic.ensure_writable_dir: an output folder that cannot be written fails before any work."""

from __future__ import annotations

import os
import stat

import pytest

from gatepose.atomic import ensure_writable_dir, ensure_writable_parent
from gatepose.errors import ConfigError


def unwritable_out(tmp_path):
    """A path no process can create a folder at: under a read-only folder, or (as root,
    where chmod does not stop writes) under a regular file."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    if not os.access(ro, os.W_OK):
        return ro / "out"
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    return blocker / "out"


def test_writable_and_creatable_pass(tmp_path):
    assert ensure_writable_dir(tmp_path) == tmp_path
    deep = tmp_path / "a" / "b" / "c"
    assert ensure_writable_dir(deep) == deep
    assert not (tmp_path / "a").exists()  # a check, not a mkdir


def test_unwritable_names_flag_and_path(tmp_path):
    out = unwritable_out(tmp_path)
    try:
        with pytest.raises(ConfigError, match=r"^--out .*out: ") as e:
            ensure_writable_dir(out)
        assert str(out) in str(e.value) and "\n" not in str(e.value)
        with pytest.raises(ConfigError, match=r"^FLIGHT_DIR "):
            ensure_writable_dir(out, flag="FLIGHT_DIR")
    finally:
        (tmp_path / "ro").chmod(stat.S_IRWXU)


def test_a_file_in_the_place_of_the_folder(tmp_path):
    f = tmp_path / "report.json"
    f.write_text("{}")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        ensure_writable_dir(f)


def test_a_file_output_needs_a_writable_parent(tmp_path):
    existing = tmp_path / "b.mcap"
    existing.write_text("x")
    assert ensure_writable_parent(existing) == existing  # replacing it is the writer's call
    assert ensure_writable_parent(tmp_path / "new" / "b.mcap") == tmp_path / "new" / "b.mcap"
    out = unwritable_out(tmp_path) / "b.mcap"
    try:
        with pytest.raises(ConfigError, match=r"^--out .*b\.mcap: "):
            ensure_writable_parent(out)
    finally:
        (tmp_path / "ro").chmod(stat.S_IRWXU)
