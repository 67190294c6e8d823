"""Paths of one TII flight folder, as the dataset is released (``../shared/spec/tii-dataset.md``)::

    <root>/<name>/
        <name>_cam_ts_sync.csv        all signals at the camera timestamps
        <name>_500hz_freq_sync.csv    all signals at 500 Hz
        camera_<name>/                JPEG frames {IMG_NUM:05d}_{TIMESTAMP}.jpg (µs)
        label_<name>/                 YOLO-pose TXT per frame (same stem); older copies: labels_<name>/
        csv_raw/                      per-sensor CSVs the two sync CSVs are built from
            camera_<name>.csv, mocap_<name>.csv, gate_corners_<name>.csv
            ros2bag_dump/{imu,motors_thrust,channels,battery}_<name>.csv
        ros2bag_<name>/               ROS 2 sqlite3 bag (drone_racing_msgs types)

The label folder is ``label_<name>/`` (what TII's ``label_visualization.py`` reads and the
released data holds); the dataset README says ``labels_<name>/``, so both are read.
Re-exported from :mod:`gatepose.dataset.tii`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["FlightLayout", "frame_filename", "LABEL_DIR_PREFIXES", "CAM_SUFFIX", "HZ_SUFFIX",
           "RAW_SENSORS", "RAW_ROS_SENSORS"]

CAM_SUFFIX = "_cam_ts_sync.csv"
HZ_SUFFIX = "_500hz_freq_sync.csv"
#: Label folder prefixes, the written one first (``label_``), then the README's spelling.
LABEL_DIR_PREFIXES = ("label_", "labels_")
#: Per-sensor CSVs of ``csv_raw/`` (``<sensor>_<name>.csv``) and those under ``ros2bag_dump/``.
RAW_SENSORS = ("camera", "mocap", "gate_corners")
RAW_ROS_SENSORS = ("imu", "motors_thrust", "channels", "battery")


def frame_filename(index: int, timestamp_us: int) -> str:
    """The released JPEG name of frame ``index`` at ``timestamp_us``: ``00012_1691756159916137.jpg``."""
    return f"{int(index):05d}_{int(timestamp_us)}.jpg"


@dataclass(frozen=True)
class FlightLayout:
    """Paths of one flight folder in the released layout (nothing is created)."""

    root: Path
    name: str

    @classmethod
    def of(cls, root_dir: str | Path, name: str) -> "FlightLayout":
        """Layout of flight ``name`` under ``root_dir`` (the flight folder is ``root_dir/name``)."""
        return cls(Path(root_dir), str(name))

    @classmethod
    def from_dir(cls, flight_dir: str | Path) -> "FlightLayout":
        """Layout of an existing flight folder (its name is the folder's name)."""
        d = Path(flight_dir)
        return cls(d.parent, d.name)

    @property
    def dir(self) -> Path:
        return self.root / self.name

    @property
    def csv_cam(self) -> Path:
        return self.dir / f"{self.name}{CAM_SUFFIX}"

    @property
    def csv_500hz(self) -> Path:
        return self.dir / f"{self.name}{HZ_SUFFIX}"

    @property
    def camera_dir(self) -> Path:
        return self.dir / f"camera_{self.name}"

    @property
    def label_dir_candidates(self) -> tuple[Path, ...]:
        """Label folders in the order they are looked for: ``label_<name>``, ``labels_<name>``."""
        return tuple(self.dir / f"{p}{self.name}" for p in LABEL_DIR_PREFIXES)

    def find_labels_dir(self) -> Path | None:
        """The flight's existing label folder (``label_`` before ``labels_``), or None."""
        return next((d for d in self.label_dir_candidates if d.is_dir()), None)

    @property
    def labels_dir(self) -> Path:
        """The label folder: the existing one (either spelling), else ``label_<name>`` (to write)."""
        return self.find_labels_dir() or self.label_dir_candidates[0]

    @property
    def bag_dir(self) -> Path:
        return self.dir / f"ros2bag_{self.name}"

    @property
    def raw_dir(self) -> Path:
        return self.dir / "csv_raw"

    def raw_csv(self, sensor: str) -> Path:
        """``csv_raw/<sensor>_<name>.csv`` (``ros2bag_dump/`` for the flight controller's sensors)."""
        sub = self.raw_dir / "ros2bag_dump" if sensor in RAW_ROS_SENSORS else self.raw_dir
        if sensor not in RAW_SENSORS + RAW_ROS_SENSORS:
            raise ValueError(f"unknown raw sensor {sensor!r}")
        return sub / f"{sensor}_{self.name}.csv"

    def label_path(self, img_filename: str) -> Path:
        """The label TXT of an image (same stem)."""
        return self.labels_dir / (Path(img_filename).stem + ".txt")
