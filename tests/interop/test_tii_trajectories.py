"""Our trajectories against TII's own generators (``trajectory_generation/ellipse.py`` and
``lemniscate.py``, run unchanged): same path, start point, direction of travel and
reference speed over arc length (where the knots sit, the second lap's profile); ours
then keeps its acceleration cap, so it is slower where TII's reference exceeds it."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from gatepose.synth.trajectories import make_trajectory

from .conftest import TII_SCRIPTS

pytestmark = pytest.mark.slow

# the generators' reference top speeds (ellipse.py: TOP_SPEED 3.8 x X_AXIS 6 = 22.8 m/s)
GENERATOR_TOP = {"ellipse": 3.8 * 6.0, "lemniscate": 10.0}


@pytest.fixture(scope="module")
def generated(tii_python, tmp_path_factory):
    """``{kind: DataFrame}`` of TII's double_ellipse.csv / double_lemniscate.csv (t, p_*, total_vel, ...)."""
    work = tmp_path_factory.mktemp("gen") / "trajectory_generation"
    shutil.copytree(TII_SCRIPTS / "trajectory_generation", work)
    out = {}
    for kind in ("ellipse", "lemniscate"):
        r = subprocess.run([str(tii_python), f"{kind}.py"], cwd=work, capture_output=True, text=True, timeout=300,
                           env={"PATH": "/usr/bin:/bin", "HOME": str(work), "MPLBACKEND": "Agg",
                                "PYTHONPATH": str(TII_SCRIPTS / "headless"), "SHIM_OUT": str(work)})
        assert r.returncode == 0, r.stderr[-2000:]
        out[kind] = pd.read_csv(work / "csv" / f"double_{kind}.csv")
    return out


def dtw_mean(a: np.ndarray, b: np.ndarray) -> float:
    """Exact dynamic time warping (Euclidean) of (N, 3) and (M, 3), divided by the path length."""
    D = np.linalg.norm(a[:, None] - b[None], axis=2)
    acc = np.full(D.shape[1] + 1, np.inf)
    acc[0] = 0.0
    steps = np.zeros(D.shape[1] + 1)
    for i in range(D.shape[0]):
        prev, prev_steps = acc.copy(), steps.copy()
        acc[0], steps[0] = np.inf, 0
        for j in range(1, D.shape[1] + 1):  # min over (i-1, j), (i, j-1), (i-1, j-1)
            cands = ((prev[j], prev_steps[j]), (acc[j - 1], steps[j - 1]), (prev[j - 1], prev_steps[j - 1]))
            best = min(cands, key=lambda c: c[0])
            acc[j], steps[j] = best[0] + D[i, j - 1], best[1] + 1
    return float(acc[-1] / steps[-1])


@pytest.mark.parametrize("kind", ["ellipse", "lemniscate"])
def test_same_path_start_direction_and_reference_speed(generated, kind):
    g = generated[kind]
    p = g[["p_x", "p_y", "p_z"]].to_numpy()
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    ours = make_trajectory(kind, wobble_m=0.0, top_speed=GENERATOR_TOP["ellipse"], laps=2)
    assert dist[-1] == pytest.approx(ours.length_m, rel=2e-3)
    # the generator's points lie on our path at the same arc length from the same start point
    geo_p, tangent, _ = ours._geometry(dist)
    assert np.abs(geo_p - p).max() < 0.05
    np.testing.assert_allclose(p[0], geo_p[0], atol=1e-6)
    d0 = p[5] - p[0]
    assert np.dot(d0 / np.linalg.norm(d0), tangent[0]) > 0.99  # same direction of travel
    # reference speed over arc length: where the knots sit and the second lap's profile
    inner = slice(3, -3)
    ref = ours.reference_speed(dist)[inner]
    err = np.abs(ref - g["total_vel"].to_numpy()[inner])
    assert np.median(err) < 0.05 and err.max() < 0.05 * GENERATOR_TOP[kind], (np.median(err), err.max())


def test_ours_keeps_its_cap_where_the_generators_do_not(generated):
    ell = generated["ellipse"]
    assert ell["total_acc"].max() > 50.0  # TII's reference ellipse: ~55 m/s^2 into the tips
    ours = make_trajectory("ellipse", wobble_m=0.0)
    t = np.arange(0, ours.duration_s, 1 / 150)
    assert np.linalg.norm(ours.sample(t).acceleration, axis=1).max() <= 40.0 * 1.005


@pytest.mark.parametrize("kind", ["ellipse", "lemniscate"])
def test_dtw_against_the_generator(generated, kind):
    g = generated[kind][["p_x", "p_y", "p_z"]].to_numpy()[::3]  # 50 Hz
    ours = make_trajectory(kind)  # as flown: caps, smoothing and the tracking wobble
    t = np.arange(ours.config.hover_s, ours.config.hover_s + ours.motion_s, 1 / 50)
    d = dtw_mean(ours.sample(t).position, g)
    assert d < 0.15, d  # mean distance of matched points (m)
