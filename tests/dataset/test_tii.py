"""TII flight reader/writer: column-major rotations, column selection by name, round trip, dropouts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from gatepose.errors import ConfigError, InputError
from gatepose.dataset import tii
from gatepose.containers import Flight, GateLabel
from tests.factories import make_flight, make_flight_dir

# R_z(90 deg): body x -> world y, body y -> world -x. Not symmetric, so a row-major
# misread (the transpose) would map body x to world -y instead.
R_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# column-major storage, written out by hand: column 0, then column 1, then column 2
R_Z90_COLMAJOR = [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
# R_x(90 deg) for a gate: gate z -> world -y
R_X90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
R_X90_COLMAJOR = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0]


def _hand_row_csv(path, gate_ids=(2, 7), shuffle=True):
    """A two-row camera CSV written column by column, in a scrambled order, with an unknown column."""
    row = {"timestamp": 1000, "img_filename": "a.jpg", "drone_x": 1.0, "drone_y": 2.0, "drone_z": 3.0,
           "some_future_column": 42}
    row.update({f"drone_rot[{k}]": v for k, v in enumerate(R_Z90_COLMAJOR)})
    for i in gate_ids:
        row.update({f"gate{i}_int_x": 10.0 * i, f"gate{i}_int_y": 0.5, f"gate{i}_int_z": 1.5})
        row.update({f"gate{i}_int_rot[{k}]": v for k, v in enumerate(R_X90_COLMAJOR)})
    cols = list(row)
    if shuffle:
        cols = cols[::-1]
    row2 = dict(row, timestamp=2000, img_filename="b.jpg", drone_x=1.5)
    pd.DataFrame([row, row2])[cols].to_csv(path, index=False)
    return path


def test_column_major_rotation_from_hand_built_row(tmp_path):
    p = _hand_row_csv(tmp_path / "x_cam_ts_sync.csv")
    f = tii.read_flight(p)
    assert list(f.gate_ids) == [2, 7]  # any gate numbers, found by name
    np.testing.assert_allclose(f.T_w_b[0, :3, :3], R_Z90, atol=0)
    np.testing.assert_allclose(f.T_w_b[0, :3, :3] @ [1, 0, 0], [0, 1, 0], atol=0)  # body x -> world y
    np.testing.assert_allclose(f.T_w_b[:, :3, 3], [[1, 2, 3], [1.5, 2, 3]])
    np.testing.assert_allclose(f.T_w_g_rigid[0, 1, :3, :3], R_X90, atol=0)
    np.testing.assert_allclose(f.T_w_g_rigid[0, 1, :3, 3], [70.0, 0.5, 1.5])
    assert np.all(np.isnan(f.gate_markers))  # no marker columns: NaN, not an error
    assert [q.name for q in f.image_paths] == ["a.jpg", "b.jpg"]
    assert f.valid.tolist() == [True, True]


def test_any_number_of_gates(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=10, n_gates=7, name="flight-01a-trackRATM")
    f = tii.read_flight(d)
    assert f.n_gates == 7 and list(f.gate_ids) == list(range(1, 8))


def test_write_read_round_trip(tmp_path):
    src = make_flight(60, n_gates=4)
    lab = GateLabel(box_xywh=[320, 240, 100, 80], corners_px=[[280, 210], [360, 210], [360, 270], [0, 0]],
                    visibility=[2, 1, 2, 0])
    labels = [[lab] if k % 2 == 0 else [] for k in range(60)]
    src = Flight(**{**{k: getattr(src, k) for k in ("name", "timestamps_us", "T_w_b", "valid", "gate_ids",
                                                    "T_w_g_rigid", "gate_markers")}, "labels": labels})
    layout = tii.write_flight(src, tmp_path)
    assert layout.dir == tmp_path / src.name
    assert layout.csv_cam.exists() and layout.csv_500hz.exists() and layout.camera_dir.is_dir()
    header = layout.csv_cam.read_text().splitlines()[0].split(",")
    assert header == tii.column_order([1, 2, 3, 4])
    assert header[:3] == ["elapsed_time", "timestamp", "img_filename"]
    assert header.index("vbat") < header.index("drone_x") < header.index("drone_rot[8]") \
        < header.index("gate1_int_x") < header.index("gate4_int_rot[8]") < header.index("gate1_marker1_x")
    back = tii.read_flight(layout.dir)
    assert back.name == src.name
    np.testing.assert_array_equal(back.timestamps_us, src.timestamps_us)
    np.testing.assert_allclose(back.T_w_b, src.T_w_b, atol=1e-12)
    np.testing.assert_allclose(back.T_w_g_rigid, src.T_w_g_rigid, atol=1e-12)
    np.testing.assert_allclose(back.gate_markers, src.gate_markers, atol=1e-12)
    np.testing.assert_array_equal(back.valid, src.valid)
    assert back.labels is not None and len(back.labels[0]) == 1 and back.labels[1] == []
    np.testing.assert_allclose(back.labels[0][0].corners_px, lab.corners_px, atol=1e-3)
    np.testing.assert_array_equal(back.labels[0][0].visibility, lab.visibility)
    # velocities by finite differences of the positions
    v = back.table["drone_velocity_linear_x"].to_numpy()
    t = back.times_s
    x = back.T_w_b[:, 0, 3]
    np.testing.assert_allclose(v[10], (x[11] - x[9]) / (t[11] - t[9]), rtol=1e-4)  # µs-rounded stamps
    # the 500 Hz CSV is readable and spans the same time at 2 ms steps
    hz = tii.read_flight(layout.dir, csv="500hz")
    assert np.all(np.diff(hz.timestamps_us) == 2000) and hz.image_paths == []
    # a read flight written again keeps its table's extra signals
    layout2 = tii.write_flight(back, tmp_path / "again", write_500hz=False)
    again = pd.read_csv(layout2.csv_cam)
    pd.testing.assert_series_equal(again["accel_x"], back.table["accel_x"])


def test_dropouts_counted_never_crash(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=40, nan_rows=[3, 20], frozen_rows=[10, 11, 30])
    f = tii.read_flight(d)
    assert np.flatnonzero(~f.valid).tolist() == [3, 10, 11, 20, 30]
    c = tii.dropout_counts(f)
    assert (c.nan, c.frozen, c.invalid, c.rows) == (2, 3, 5, 40)
    # a partially NaN row (one rotation column empty) is a dropout too
    df = pd.read_csv(tii.FlightLayout.from_dir(d).csv_cam)
    df.loc[5, "drone_rot[4]"] = np.nan
    df.to_csv(tii.FlightLayout.from_dir(d).csv_cam, index=False)
    assert not tii.read_flight(d).valid[5]


def test_static_gate_poses_rigid_and_markers(tmp_path):
    f = make_flight(30, n_gates=4)
    truth = f.T_w_g_rigid[0]
    np.testing.assert_allclose(tii.gate_poses(f, "rigid-body"), truth, atol=1e-12)
    np.testing.assert_allclose(tii.gate_poses(f, "markers"), truth, atol=1e-9)
    with pytest.raises(ConfigError):
        tii.gate_poses(f, "nope")


def test_gate_pose_from_markers_hand_case():
    # a gate at (1, 2, 3) facing world -y: markers tl, tr, br, bl seen from its front (from +y)
    m = np.array([[1 + 1, 2, 3 + 1], [1 - 1, 2, 3 + 1], [1 - 1, 2, 3 - 1], [1 + 1, 2, 3 - 1]], float)
    T = tii.gate_pose_from_markers(m)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # normal by winding
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)  # z up
    np.testing.assert_allclose(T[:3, 1], [1, 0, 0], atol=1e-12)  # y = z x x: gate left
    # reversed marker order flips the winding, a rigid-body hint overrides it
    T2 = tii.gate_pose_from_markers(m[::-1], x_hint=[0, -1, 0])
    np.testing.assert_allclose(T2, T, atol=1e-12)
    assert np.all(np.isnan(tii.gate_pose_from_markers(np.full((4, 3), np.nan))))


def test_missing_columns_listed_by_name(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=5)
    csv = tii.FlightLayout.from_dir(d).csv_cam
    df = pd.read_csv(csv).drop(columns=["drone_rot[4]", "gate2_int_y", "gate3_marker2_z"])
    df.to_csv(csv, index=False)
    with pytest.raises(InputError) as e:
        tii.read_flight(d)
    msg = str(e.value)
    assert str(csv) in msg
    for name in ("drone_rot[4]", "gate2_int_y", "gate3_marker2_z"):
        assert name in msg
    assert "drone_rot[3]" not in msg


def test_non_numeric_cell_names_line_and_field(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=5)
    csv = tii.FlightLayout.from_dir(d).csv_cam
    df = pd.read_csv(csv)
    df["drone_y"] = df["drone_y"].astype(object)
    df.loc[2, "drone_y"] = "oops"
    df.to_csv(csv, index=False)
    with pytest.raises(InputError, match=r":4: field drone_y: not a number"):
        tii.read_flight(d)


def test_missing_flight_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        tii.read_flight(tmp_path / "flight-01a-ellipse")
    (tmp_path / "flight-02a-ellipse").mkdir()
    with pytest.raises(InputError, match="flight-02a-ellipse_cam_ts_sync.csv"):
        tii.read_flight(tmp_path / "flight-02a-ellipse")


@pytest.mark.parametrize("name, key, camera", [
    ("flight-01a-ellipse", "ellipse", "tii-ellipse-lemniscate"),
    ("flight-07a-lemniscate", "lemniscate", "tii-ellipse-lemniscate"),
    ("flight-03p-ellipse", "piloted", "tii-ellipse-lemniscate"),
    ("flight-10p-lemniscate", "piloted", "tii-ellipse-lemniscate"),
    ("flight-01a-trackRATM", "trackRATM", "tii-trackRATM-autonomous"),
    ("flight-02p-trackRATM", "piloted", "tii-trackRATM-piloted"),
])
def test_keys_from_flight_name(name, key, camera):
    assert tii.extrinsics_key_for(name) == key
    assert tii.camera_preset_for(name) == camera
    assert tii.camera_for_flight(name).name == camera


def test_unknown_flight_name():
    with pytest.raises(ConfigError, match="extrinsics"):
        tii.extrinsics_key_for("my-flight")
    with pytest.raises(ConfigError):
        tii.camera_preset_for("my-flight")


@pytest.mark.parametrize("name, tilt_deg", [("flight-01a-ellipse", 50), ("flight-07a-lemniscate", 40),
                                            ("flight-03p-ellipse", 60)])
def test_T_b_c_tilt_and_axes(name, tilt_deg):
    # frames.md / thesis: camera forward tilted up by the flight kind's angle, camera x = body right
    T = tii.load_T_b_c(flight_name=name)
    a = np.deg2rad(tilt_deg)
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, 1], [np.cos(a), 0, np.sin(a)], atol=2e-4)
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(T[:3, 3], [0.091422, 0.024722, 0.055073])


def test_T_b_c_key_override_and_errors(tmp_path):
    a = tii.load_T_b_c(flight_name="flight-01a-ellipse", key="lemniscate")
    np.testing.assert_allclose(a, tii.load_T_b_c(flight_name="flight-07a-lemniscate"))
    with pytest.raises(ConfigError, match="'nope'"):
        tii.load_T_b_c(key="nope")
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="x.json"):
        tii.load_T_b_c(bad)
    with pytest.raises(InputError, match="not found"):
        tii.load_T_b_c(tmp_path / "missing.json")


def _drop(*names):
    return lambda df: df.drop(columns=list(names))


def _add_marker_only_gate(df):
    extra = pd.DataFrame({f"gate9_marker{j}_{a}": 0.0 for j in range(1, 5) for a in "xyz"}, index=df.index)
    return pd.concat([df, extra], axis=1)


def _set(col, row, value):
    def f(df):
        df[col] = df[col].astype(object)
        df.loc[row, col] = value
        return df
    return f


@pytest.mark.parametrize("edit, expected", [
    (_drop("timestamp"), ["missing columns: timestamp"]),
    (_drop("img_filename"), ["missing columns: img_filename"]),
    (_drop("drone_x", "drone_rot[8]"), ["drone_x", "drone_rot[8]"]),
    (_drop("gate2_int_x"), ["missing columns: gate2_int_x"]),
    (_drop("gate4_int_rot[0]", "gate1_marker4_y"), ["gate4_int_rot[0]", "gate1_marker4_y"]),
    (_add_marker_only_gate, ["gate9_int_x", "gate9_int_rot[8]"]),
    (_set("gate3_int_rot[2]", 1, "x1"), [":3: field gate3_int_rot[2]: not a number"]),
    (_set("timestamp", 2, np.nan), [":4: field timestamp"]),
    (_set("drone_x", 3, 1e9), [":5: field drone_x: 1e+09 m is outside any arena"]),
    (_set("gate2_int_z", 0, -2500.0), [":2: field gate2_int_z: -2500 m"]),
    (lambda df: df.assign(**{f"drone_rot[{k}]": 0.0 for k in range(9)}),
     [":2: field drone_rot[0..8]: not a rotation matrix (determinant 0"]),
    (lambda df: df.assign(**{f"gate1_int_rot[{k}]": 2 * df[f"gate1_int_rot[{k}]"] for k in range(9)}),
     [":2: field gate1_int_rot[0..8]: not a rotation matrix (determinant 8"]),  # scaled by 2
])
def test_csv_errors(tmp_path, edit, expected):
    d = make_flight_dir(tmp_path, n_frames=5)
    csv = tii.FlightLayout.from_dir(d).csv_cam
    edit(pd.read_csv(csv)).to_csv(csv, index=False)
    with pytest.raises(InputError) as e:
        tii.read_flight(d)
    msg = str(e.value)
    assert msg.startswith(str(csv))
    for part in expected:
        assert part in msg


def test_empty_csv_is_an_input_error(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=5)
    tii.FlightLayout.from_dir(d).csv_cam.write_text("")
    with pytest.raises(InputError, match="cannot parse CSV"):
        tii.read_flight(d)


def test_a_header_only_csv_is_one_input_error(tmp_path, capsys):
    from gatepose.cli.main import main

    d = make_flight_dir(tmp_path, n_frames=5)
    csv = tii.FlightLayout.from_dir(d).csv_cam
    csv.write_text(csv.read_text().splitlines()[0] + "\n")
    with pytest.raises(InputError, match=f"^{csv}: no data rows"):
        tii.read_flight(d)
    assert main(["label", "project", str(d), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no data rows" in err


def test_a_csv_cut_off_mid_line_is_an_input_error(tmp_path):
    d = make_flight_dir(tmp_path, n_frames=5)
    csv = tii.FlightLayout.from_dir(d).csv_cam
    text = csv.read_text()
    assert len(tii.read_flight(d)) == 5
    csv.write_text(text.rstrip("\n"))  # whole last row, only the line end missing: fine
    assert len(tii.read_flight(d)) == 5
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    n_cols = text.split("\n", 1)[0].count(",") + 1
    csv.write_text(text.rstrip("\n")[: -len(last) // 2])  # the last row cut in the middle
    with pytest.raises(InputError, match=rf"^{csv}:6: last row cut off \(\d+ of {n_cols} fields"):
        tii.read_flight(d)


# ------------------------------------------------------------------ layout as released
def test_released_names_label_folder_and_500hz_image_column(tmp_path):
    src = make_flight(30, n_gates=4, nan_rows=[7, 8])
    lab = GateLabel(box_xywh=[320, 240, 100, 80], corners_px=[[280, 210], [360, 210], [360, 270], [280, 270]],
                    visibility=[2, 2, 2, 2])
    src = Flight(**{**{k: getattr(src, k) for k in ("name", "timestamps_us", "T_w_b", "valid", "gate_ids",
                                                    "T_w_g_rigid", "gate_markers")}, "labels": [[lab]] * 30})
    layout = tii.write_flight(src, tmp_path)
    cam = pd.read_csv(layout.csv_cam)
    ts = src.timestamps_us
    # {IMG_NUM:05d}_{TIMESTAMP}.jpg, and the timestamp after the last "_" is the row's (create_std_bag.py)
    assert cam["img_filename"].tolist() == [f"{k:05d}_{t}.jpg" for k, t in enumerate(ts)]
    assert [int(f.rsplit("_", 1)[-1].split(".")[0]) for f in cam["img_filename"]] == ts.tolist()
    assert (layout.dir / f"label_{src.name}" / f"00000_{ts[0]}.txt").is_file()
    assert not (layout.dir / f"labels_{src.name}").exists()
    hz = pd.read_csv(layout.csv_500hz)
    assert list(hz.columns) == tii.column_order([1, 2, 3, 4])
    # each 500 Hz row names its nearest frame; no empty pose field (interpolated over valid rows)
    k = np.abs(hz["timestamp"].to_numpy()[:, None] - ts[None, :]).argmin(axis=1)
    assert hz["img_filename"].tolist() == cam["img_filename"].to_numpy()[k].tolist()
    pose = [f"drone_{a}" for a in "xyz"] + [f"drone_rot[{i}]" for i in range(9)]
    assert cam[pose].isna().any(axis=1).sum() == 2 and not hz[pose].isna().any().any()


@pytest.mark.parametrize("prefix", ["label_", "labels_"])
def test_both_label_folder_spellings_are_read(tmp_path, prefix):
    d = make_flight_dir(tmp_path, n_frames=20, with_labels=True)
    written = d / f"label_{d.name}"
    if prefix != "label_":
        written.rename(d / f"{prefix}{d.name}")
    fl = tii.read_flight(d)
    assert fl.labels is not None and sum(len(x or []) for x in fl.labels) > 0
    assert tii.FlightLayout.from_dir(d).labels_dir == d / f"{prefix}{d.name}"


def test_no_label_folder_says_which_names_were_tried(tmp_path, caplog):
    d = make_flight_dir(tmp_path, n_frames=10)
    with caplog.at_level("WARNING"):
        fl = tii.read_flight(d)
    assert fl.labels is None
    assert f"label_{d.name}/" in caplog.text and f"labels_{d.name}/" in caplog.text


def test_map_labels_reads_a_label_folder_flight(tmp_path, capsys):
    from gatepose.cli.main import main

    d = make_flight_dir(tmp_path, name="flight-06a-ellipse", n_frames=60, with_labels=True, with_images=True)
    assert (d / "label_flight-06a-ellipse").is_dir()
    assert main(["map", str(d), "--labels", "--mapper", "track", "--json"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["source"] == "labels" and len(data["gates"]) == 4
