"""How the localiser's APE moves with the map it is given (issue 19): the MoCap gates as a
`gatepose map` result (its 5 cm map noise), the MoCap gates perturbed by N(0, 1.5 cm) and
N(0, 1 deg) per axis, and a `gatepose map` result's gates as a track file with a smaller
map noise; detector + crop refinement, built-in camera, the detector replayed.

Usage::

    .venv/bin/python bench/bench_map_sensitivity.py FLIGHT_DIR --map MAP_TRACK.json --work DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))


def maps(result: dict, work: Path, seeds=(0, 1, 2), sigmas=(0.02, 0.003)) -> dict:
    """``{label: map file}`` built from a `gatepose map` result (its MoCap gates and its map)."""
    from gatepose.geometry import axis_angle_to_matrix

    T_true = np.array(result["mocap_T_w_g"])
    M, hits = np.array(result["map_T_w_g"]), np.array(result["map_hits"])
    M = M[hits >= 0.2 * hits.max()]  # what load_gate_map keeps

    def write(tag, Ts, sigma=None):
        p = work / f"{tag}.json"
        body = ({"map_T_w_g": [T.tolist() for T in Ts], "map_hits": [100] * len(Ts)} if sigma is None
                else {"gates": [{"T_w_g": T.tolist()} for T in Ts], "sigma_m": sigma})
        p.write_text(json.dumps(body))
        return p

    out = {"MoCap gates as a gatepose map (5 cm)": write("mocap-as-gatepose-map", T_true)}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        P = []
        for T in T_true:
            Q = T.copy()
            Q[:3, :3] = T[:3, :3] @ axis_angle_to_matrix(np.deg2rad(rng.normal(0, 1.0, 3)))
            Q[:3, 3] += rng.normal(0, 0.015, 3)
            P.append(Q)
        out[f"MoCap gates perturbed, seed {seed} (5 cm)"] = write(f"mocap-perturbed-{seed}", P)
    for s in sigmas:
        out[f"the map as a track file ({100 * s:g} cm)"] = write(f"map-sigma-{s:g}", M, s)
    return out


def main(argv: list[str] | None = None) -> int:
    from bench.bench_localize import MODEL, ReplayDetector, _localize
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight")
    ap.add_argument("--map", required=True, help="a gatepose map result (map_track.json)")
    ap.add_argument("--work", required=True)
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    config = PipelineConfig(detector=DetectorConfig(threads=1), refine=RefinementConfig(mode="crop"))
    det = ReplayDetector(config.detector.make_detector(MODEL))
    cases = {"MoCap map (3 mm)": "mocap", **maps(json.loads(Path(args.map).read_text()), work)}
    for label, spec in cases.items():
        r = _localize(Path(args.flight), work / f"loc-{Path(spec).stem}", config, det, spec, None)["rows"][0]
        print(f"{Path(args.flight).name} | {label} | filter APE RMS {r['ape_rms_m']:.3f} m, max {r['ape_max_m']:.3f}",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
