"""Tiny synthetic pose data for the training tests: gate quads drawn with cv2 on noise.

Independent of the other engineers' generators: TII-layout flight folders
(``<flight>/camera_<flight>/*.jpg``, ``labels_<flight>/*.txt``) and one scene set
(``images/``, ``labels/``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# Before any Ultralytics import in this test session: project-local settings, offline.
os.environ.setdefault("YOLO_OFFLINE", "1")


def draw_gate_image(rng: np.random.Generator, w: int = 128, h: int = 96, n_gates: int = 1):
    """(image_bgr (h, w, 3) uint8, label lines) with ``n_gates`` gate frames on noise.

    Each gate: a dark-orange square frame; the label's corners are the frame's INNER
    corners tl, tr, br, bl, all visible (v = 2), normalised like TII labels.
    """
    import cv2

    img = rng.integers(60, 200, size=(h, w, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (5, 5), 0)
    lines = []
    for _ in range(n_gates):
        s = rng.uniform(0.25, 0.45) * h  # inner size
        t = max(3.0, 0.25 * s)  # frame thickness
        cx = rng.uniform(s / 2 + t + 1, w - s / 2 - t - 1)
        cy = rng.uniform(s / 2 + t + 1, h - s / 2 - t - 1)
        skew = rng.uniform(-0.15, 0.15) * s
        inner = np.array([[cx - s / 2, cy - s / 2 + skew], [cx + s / 2, cy - s / 2 - skew],
                          [cx + s / 2, cy + s / 2 + skew], [cx - s / 2, cy + s / 2 - skew]])
        c = inner.mean(0)
        outer = c + (inner - c) * (1 + 2 * t / s)
        color = tuple(int(v) for v in rng.integers(0, 60, 3)) if rng.random() < 0.5 else (20, 90, 230)
        cv2.fillPoly(img, [np.round(outer).astype(np.int32)], color)
        cv2.fillPoly(img, [np.round(inner).astype(np.int32)],
                     tuple(int(v) for v in rng.integers(100, 255, 3)))
        x0, y0 = outer.min(0)
        x1, y1 = outer.max(0)
        vals = [(x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h]
        for x, y in inner:
            vals += [x / w, y / h, 2]
        lines.append("0 " + " ".join(f"{v:.6f}" if not isinstance(v, int) else str(v) for v in vals))
    return img, lines


def make_tii_flight(root: Path, name: str, n: int, seed: int) -> Path:
    """A TII-layout flight folder with ``n`` tiny images and labels (no CSV)."""
    import cv2

    rng = np.random.default_rng(seed)
    d = root / name
    (d / f"camera_{name}").mkdir(parents=True)
    (d / f"labels_{name}").mkdir(parents=True)
    for i in range(n):
        img, lines = draw_gate_image(rng)
        stem = f"frame_{i:05d}"
        cv2.imwrite(str(d / f"camera_{name}" / f"{stem}.jpg"), img)
        (d / f"labels_{name}" / f"{stem}.txt").write_text("\n".join(lines) + "\n")
    return d


def make_scene_set(root: Path, name: str, n: int, seed: int) -> Path:
    import cv2

    rng = np.random.default_rng(seed)
    d = root / name
    (d / "images").mkdir(parents=True)
    (d / "labels").mkdir(parents=True)
    for i in range(n):
        img, lines = draw_gate_image(rng, n_gates=2)
        cv2.imwrite(str(d / "images" / f"scene_{i:05d}.jpg"), img)
        (d / "labels" / f"scene_{i:05d}.txt").write_text("\n".join(lines) + "\n")
    return d


@pytest.fixture(scope="session")
def tiny_sources(tmp_path_factory):
    """(flights root, scenes root): flights 01 (train, 8 img) and 06 (val, 4 img), scenes (4)."""
    root = tmp_path_factory.mktemp("tiny_sources")
    flights = root / "autonomous"
    make_tii_flight(flights, "flight-01a-ellipse", 8, seed=1)
    make_tii_flight(flights, "flight-06a-ellipse", 4, seed=6)
    scenes = make_scene_set(root / "scenes", "scenes-s0", 4, seed=10)
    return flights, scenes


@pytest.fixture(scope="session")
def tiny_dataset(tiny_sources, tmp_path_factory):
    """A built dataset (DatasetBuildResult) over ``tiny_sources``."""
    from gatepose.train.dataset_yaml import build_dataset

    flights, scenes = tiny_sources
    out = tmp_path_factory.mktemp("tiny_dataset")
    return build_dataset([flights], [scenes], ["flight-06a-ellipse"], out)


def _is_local(address) -> bool:
    import ipaddress

    if isinstance(address, (str, bytes)):  # AF_UNIX path
        return True
    host = address[0] if isinstance(address, tuple) and address else address
    if host in ("localhost", "", None):
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False  # a host name: would need DNS + a remote connect
    return ip.is_loopback or ip.is_unspecified


def _is_ip(host: str) -> bool:
    import ipaddress

    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


class NetworkAttempt(AssertionError):
    pass


@pytest.fixture
def no_network(monkeypatch):
    """Fail on any socket connection to a non-local address or remote name lookup.

    Yields the list of attempts; the test fails at teardown if it is not empty.
    """
    import socket

    attempts: list = []
    real_connect, real_connect_ex = socket.socket.connect, socket.socket.connect_ex
    real_create = socket.create_connection

    def connect(self, address, *a, **k):
        if not _is_local(address):
            attempts.append(address)
            raise NetworkAttempt(f"network connection attempted: {address}")
        return real_connect(self, address, *a, **k)

    def connect_ex(self, address, *a, **k):
        if not _is_local(address):
            attempts.append(address)
            raise NetworkAttempt(f"network connection attempted: {address}")
        return real_connect_ex(self, address, *a, **k)

    def create_connection(address, *a, **k):
        if not _is_local(address):
            attempts.append(address)
            raise NetworkAttempt(f"network connection attempted: {address}")
        return real_create(address, *a, **k)

    real_getaddrinfo = socket.getaddrinfo

    def getaddrinfo(host, *a, **k):  # name lookups of remote hosts count too
        h = host.decode() if isinstance(host, bytes) else host
        if h not in (None, "", "localhost") and not _is_local((h,)) and not _is_ip(h):
            attempts.append((h, "dns"))
            raise NetworkAttempt(f"name lookup attempted: {h}")
        return real_getaddrinfo(host, *a, **k)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket.socket, "connect_ex", connect_ex)
    monkeypatch.setattr(socket, "create_connection", create_connection)
    yield attempts
    assert not attempts, f"network connections attempted: {attempts}"
