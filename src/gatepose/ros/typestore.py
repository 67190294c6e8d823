"""rosbags type stores: the distro's standard types, gatepose's bundled ``.msg`` packages,
a user's ``.msg`` folders (``--msg-dir``) and a bag's embedded definitions.

Re-exported from :mod:`gatepose.ros.msgs`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Sequence

from gatepose.errors import InputError, MissingDependencyError

__all__ = ["MSG_DIR", "BUNDLED_PACKAGES", "DISTROS", "normalize_msgtype", "types_from_msg_dir",
           "bundled_types", "build_typestore"]

#: Folder of the bundled ``.msg`` files, one sub-folder per ROS package.
MSG_DIR = Path(__file__).resolve().parent / "msg"
BUNDLED_PACKAGES = ("vision_msgs", "gatepose_msgs", "drone_racing_msgs")
#: rosbags type stores per ROS 2 distribution name.
DISTROS = {"humble": "ROS2_HUMBLE", "jazzy": "ROS2_JAZZY", "iron": "ROS2_IRON",
           "kilted": "ROS2_KILTED"}

# --------------------------------------------------------------------------- typestore
def normalize_msgtype(name: str) -> str:
    """``pkg/msg/Name`` for ``pkg/Name`` (ROS 1 / rosbag2-py style) or ``pkg/msg/Name``;
    any other spelling (``pkg/srv/Name``, a bare name) is returned unchanged."""
    parts = str(name).strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return str(name).strip()


def types_from_msg_dir(path: str | Path, package: str | None = None) -> dict:
    """Parse every ``*.msg`` file of a folder into rosbags' type dictionary.

    Accepts ``<pkg>/msg/*.msg`` (a ROS package, e.g. a clone of ``drone_racing_msgs``),
    ``<pkg>/*.msg`` or a folder of package folders (like ``ros/msg``). The package name
    is ``package`` or the folder's name (the parent's when the folder is ``msg``).

    Returns:
        ``{"pkg/msg/Name": parsetree}`` for ``Typestore.register``.
    """
    _rosbags()
    from rosbags.typesys import get_types_from_msg

    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: message folder not found")
    if (path / "msg").is_dir():
        path = path / "msg"
    files = sorted(path.glob("*.msg"))
    types: dict = {}
    if not files:  # a folder of packages
        subs = [p for p in sorted(path.iterdir()) if p.is_dir()]
        for sub in subs:
            types.update(types_from_msg_dir(sub))
        if not types:
            raise InputError(f"{path}: no .msg files found")
        return types
    pkg = package or (path.parent.name if path.name == "msg" else path.name)
    for f in files:
        try:
            types.update(get_types_from_msg(f.read_text(encoding="utf-8"), f"{pkg}/msg/{f.stem}"))
        except Exception as e:  # rosbags raises its own parser errors
            raise InputError(f"{f}: cannot parse message definition ({e})") from None
    return types


def bundled_types(packages: Sequence[str] = BUNDLED_PACKAGES) -> dict:
    """Type dictionary of the bundled ``.msg`` packages (see :data:`BUNDLED_PACKAGES`)."""
    types: dict = {}
    for pkg in packages:
        types.update(types_from_msg_dir(MSG_DIR / pkg, package=pkg))
    return types


def _rosbags():
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise MissingDependencyError("bags need rosbags: pip install 'gatepose[ros]'") from None


def build_typestore(distro: str = "humble", msg_dirs: Iterable[str | Path] = (),
                    connections: Iterable[Any] = ()):
    """A rosbags ``Typestore`` with the distro's standard types and gatepose's own.

    Precedence (later wins): the distro's types < bundled ``.msg`` packages < the
    ``.msg`` folders in ``msg_dirs`` (e.g. the real ``drone_racing_msgs``) < definitions
    embedded in a bag's ``connections`` (rosbags ``Connection`` objects).
    """
    _rosbags()
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg

    if distro not in DISTROS:
        raise InputError(f"unknown ROS 2 distro '{distro}'; choose from {sorted(DISTROS)}")
    if not hasattr(Stores, DISTROS[distro]):
        raise InputError(f"this rosbags version has no '{distro}' type store; upgrade rosbags")
    base = get_typestore(getattr(Stores, DISTROS[distro]))
    types = dict(base.fielddefs)
    types.update(bundled_types())
    for d in msg_dirs:
        types.update(types_from_msg_dir(d))
    sep = "=" * 80 + "\n"
    for conn in connections:
        fmt, text = conn.msgdef.format, conn.msgdef.data
        try:
            if fmt == MessageDefinitionFormat.MSG and text:
                types.update(get_types_from_msg(text, normalize_msgtype(conn.msgtype)))
            elif fmt == MessageDefinitionFormat.IDL and text:
                parts = text.split(sep)[1:] if text.startswith(f"{sep}IDL: ") else [text]
                for part in parts:
                    types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ")
                                                    else part))
        except Exception as e:
            raise InputError(f"topic {conn.topic}: cannot parse the bag's definition of "
                             f"{conn.msgtype} ({e})") from None
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store
