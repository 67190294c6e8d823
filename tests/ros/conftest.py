"""Shared fixtures of the ROS tests: a short simulated flight whose JPEGs show its gates.

The gates are drawn like the tiny test model's training images (a bright outer frame,
a dark noisy opening) at their projected positions, so the model finds some of them and
PnP, mapper and bag replay all have real work to compare.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
TINY_ONNX = DATA / "tiny-pose.onnx"


def draw_flight_gates(flight_dir: Path, seed: int = 0) -> int:
    """Overwrite every JPEG of a flight folder with its gates drawn in; returns the images with a gate."""
    import cv2

    from gatepose import geometry as geo
    from gatepose.dataset.tii import camera_for_flight, gate_poses, load_T_b_c, read_flight
    from gatepose.gate import GateModel

    flight = read_flight(flight_dir, read_labels=False)
    cam = camera_for_flight(flight.name)
    T_b_c = load_T_b_c(flight_name=flight.name)
    gm = GateModel()
    T_w_g = gate_poses(flight)
    rng = np.random.default_rng(seed)
    n_with = 0
    for k, path in enumerate(flight.image_paths):
        img = cv2.GaussianBlur(rng.integers(0, 90, (cam.height, cam.width, 3), dtype=np.uint8), (5, 5), 0)
        T_c_w = geo.invert(flight.T_w_b[k] @ T_b_c)
        drawn = False
        for T in T_w_g:
            T_c_g = T_c_w @ T
            outer, ok_o = cam.project(geo.transform_points(T_c_g, gm.outer_corners()), require_in_image=False)
            inner, ok_i = cam.project(geo.transform_points(T_c_g, gm.inner_corners()), require_in_image=False)
            if not (ok_o.all() and ok_i.all()) or T_c_g[2, 3] > 25:
                continue
            if np.abs(outer).max() > 4000:
                continue
            cv2.fillPoly(img, [np.round(outer).astype(np.int32)], (40, 200, 250), lineType=cv2.LINE_AA)
            mask = np.zeros(img.shape[:2], np.uint8)
            cv2.fillPoly(mask, [np.round(inner).astype(np.int32)], 255, lineType=cv2.LINE_AA)
            hole = rng.integers(0, 60, img.shape, dtype=np.uint8)
            img = np.where(mask[..., None] > 127, hole, img).astype(np.uint8)
            drawn = True
        n_with += drawn
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    return n_with


@pytest.fixture(scope="module")
def gate_flight(tmp_path_factory) -> Path:
    """A 40-frame simulated flight folder (TII format) with gates drawn in its images."""
    from tests.factories import make_flight_dir

    root = tmp_path_factory.mktemp("ros_flight")
    flight_dir = make_flight_dir(root, n_frames=40, with_images=True)
    draw_flight_gates(flight_dir)
    return flight_dir
