"""Writing ROS 2 bags with rosbags: an atomic bag (temporary name, renamed when complete) and
connections by topic serialising with one typestore. Used by :mod:`gatepose.ros.bags` and
:mod:`gatepose.ros.tii_bag`."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from gatepose.errors import ConfigError, InputError

__all__ = ["STORAGE_FORMATS", "qos_profiles", "atomic_bag", "BagOut"]

STORAGE_FORMATS = ("mcap", "sqlite3")


def qos_profiles(transient_local: bool = False, best_effort: bool = False) -> list:
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                    QosTime)

    zero = QosTime(0, 0)
    return [Qos(QosHistory.KEEP_LAST, 1 if transient_local else 10,
                QosReliability.BEST_EFFORT if best_effort else QosReliability.RELIABLE,
                QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
                zero, zero, QosLiveliness.AUTOMATIC, zero, False)]


@contextmanager
def atomic_bag(out: Path, storage: str, overwrite: bool) -> Iterator[Any]:
    """A rosbags ``Writer`` on a temporary bag next to ``out``; renamed to ``out`` on success.

    ``out`` ending in ``.mcap`` (MCAP) or ``.db3`` (sqlite3) becomes that single storage
    file; any other name a bag directory with ``metadata.yaml``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    out = Path(out)
    single = out.suffix in (".mcap", ".db3")
    if single:
        storage = "mcap" if out.suffix == ".mcap" else "sqlite3"
    if storage not in STORAGE_FORMATS:
        raise ConfigError(f"bag format must be one of {list(STORAGE_FORMATS)}, got '{storage}'")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise InputError(f"{out}: exists already (pass --overwrite to replace it)")
    out.parent.mkdir(parents=True, exist_ok=True)
    # the bag is written as <tmp>/<out.name>, so its storage file (named after its folder)
    # and metadata.yaml carry the final name when the folder is moved to ``out``
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(tmp / out.name, version=9, storage_plugin=plugin)
    ok = False
    try:
        writer.open()
        yield writer
        writer.close()
        ok = True
    finally:
        if not ok:
            try:
                writer.close()
            except Exception:
                pass
            shutil.rmtree(tmp, ignore_errors=True)
    # replace the target only now that the new bag is complete
    if out.is_dir() and not out.is_symlink():
        shutil.rmtree(out)
    elif out.exists() or out.is_symlink():
        out.unlink()
    if single:
        ext = ".mcap" if storage == "mcap" else ".db3"
        os.replace(sorted((tmp / out.name).glob(f"*{ext}"))[0], out)
    else:
        os.replace(tmp / out.name, out)
    shutil.rmtree(tmp, ignore_errors=True)


class BagOut:
    """Connections of an output bag by topic, serialising with one typestore."""

    def __init__(self, writer: Any, typestore: Any):
        self.writer, self.ts, self.conns, self.counts = writer, typestore, {}, {}

    def add(self, topic: str, msgtype: str, qos: list | None = None) -> None:
        self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts,
                                                       offered_qos_profiles=qos or [])
        self.counts[topic] = 0

    def write(self, topic: str, ns: int, msg: Any) -> None:
        conn = self.conns[topic]
        self.writer.write(conn, int(ns), self.ts.serialize_cdr(msg, conn.msgtype))
        self.counts[topic] += 1

    def write_raw(self, topic: str, ns: int, raw: bytes | memoryview) -> None:
        self.writer.write(self.conns[topic], int(ns), raw)
        self.counts[topic] += 1
