"""How much work a round of review is: machine labels against corrected labels.

The review loop (thesis 3.4.3 step 4, ``gatepose label model`` -> review -> ``gatepose
dataset import``) is worth what it saves a person. :func:`compare_labels` counts, per
gate, what a reviewer has to do to turn the machine's labels into the truth:

- **ok**: matched (box IoU >= ``min_iou``) and every labelled corner within ``tol_px``;
- **fix**: matched, but some corner is further off (``n_corners_to_move`` counts them);
- **add**: a true gate with no machine label;
- **delete**: a machine gate with no true gate.

``corrections = fix + add + delete`` is the number of gates a reviewer touches. With the
review list (``review.csv`` of ``gatepose label model``) it also says how many of those
gates the list's first ``k`` rows hold (the list is worth it when few rows hold most).
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gatepose.errors import InputError

__all__ = ["LabelDiff", "compare_labels"]


@dataclass
class LabelDiff:
    """Counts of :func:`compare_labels` (gates) and where the review list puts the errors."""

    n_images: int
    n_truth: int
    n_machine: int
    ok: int
    fix: int
    add: int
    delete: int
    n_corners_to_move: int
    tol_px: float
    corner_median_px: float
    review_found: dict = field(default_factory=dict)  # k -> wrong machine gates among the first k rows

    @property
    def corrections(self) -> int:
        return self.fix + self.add + self.delete

    def to_dict(self) -> dict:
        return {**asdict(self), "corrections": self.corrections}

    def summary(self) -> str:
        s = (f"{self.n_images} images: {self.n_truth} true gates, {self.n_machine} machine gates; "
             f"ok {self.ok}, fix {self.fix} ({self.n_corners_to_move} corners > {self.tol_px:g} px), "
             f"add {self.add}, delete {self.delete}: {self.corrections} corrections; "
             f"corner median {self.corner_median_px:.2f} px")
        if self.review_found:
            s += "; review list: " + ", ".join(f"first {k} rows hold {v}" for k, v in self.review_found.items())
        return s


def _image_diff(machine: list, truth: list, tol_px: float, min_iou: float):
    """(ok, fix, add, delete, corners to move, corner errors, wrong flags per machine gate)."""
    mb = np.array([g.box_xyxy for g in machine], float).reshape(-1, 4)
    tb = np.array([g.box_xyxy for g in truth], float).reshape(-1, 4)
    from gatepose.boxes import match_boxes

    match = match_boxes(mb, tb, min_iou)
    ok = fix = move = 0
    errors: list[float] = []
    wrong = np.ones(len(machine), bool)
    for i, t in enumerate(match):
        if t < 0:
            continue
        both = (np.asarray(machine[i].visibility) > 0) & (np.asarray(truth[t].visibility) > 0)
        d = np.linalg.norm(np.asarray(machine[i].corners_px) - np.asarray(truth[t].corners_px), axis=1)[both]
        # a corner only one side labelled is a corner to place (or remove) as well
        n_bad = int(np.sum(d > tol_px)) + int(np.sum((np.asarray(machine[i].visibility) > 0)
                                                     != (np.asarray(truth[t].visibility) > 0)))
        errors += d.tolist()
        if n_bad:
            fix, move = fix + 1, move + n_bad
        else:
            ok, wrong[i] = ok + 1, False
    add = len(truth) - int(np.sum(match >= 0))
    delete = int(np.sum(match < 0))
    return ok, fix, add, delete, move, errors, wrong


def _review_rows(review_csv: Path) -> list[tuple[str, int]]:
    with open(review_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and not {"image", "gate"} <= set(rows[0]):
        raise InputError(f"{review_csv}: expected columns 'image' and 'gate'")
    return [(Path(r["image"]).stem, int(r["gate"])) for r in rows]


def compare_labels(machine_dir: str | Path, truth_yaml: str | Path, split: str = "val", tol_px: float = 3.0,
                   min_iou: float = 0.5, review_csv: str | Path | None = None,
                   ks: tuple = (10, 25, 50, 100)) -> LabelDiff:
    """Compare machine labels (``machine_dir``: YOLO-pose TXT files, found by image stem
    anywhere below it) with the truth of a dataset split (``truth_yaml``), see module doc.

    ``review_csv``: the review list of ``gatepose label model`` (rows ``image``, ``gate``,
    most doubtful first); then ``review_found[k]`` = wrong machine gates (fix or delete)
    among its first ``k`` rows.
    """
    import cv2

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path

    machine_dir = Path(machine_dir)
    if not machine_dir.is_dir():
        raise InputError(f"{machine_dir}: machine label folder not found")
    files = {p.stem: p for p in machine_dir.rglob("*.txt")}
    images, _ = dataset_images(truth_yaml, split)
    tot = dict(ok=0, fix=0, add=0, delete=0, move=0, n_truth=0, n_machine=0)
    errors: list[float] = []
    wrong_keys: set = set()
    for img in images:
        h, w = cv2.imread(str(img), cv2.IMREAD_UNCHANGED).shape[:2]
        lp = label_path(img)
        truth = read_labels(lp, w, h) if lp.is_file() else []
        mp = files.get(img.stem)
        machine = read_labels(mp, w, h) if mp is not None else []
        ok, fix, add, delete, move, err, wrong = _image_diff(machine, truth, tol_px, min_iou)
        for k, v in zip(("ok", "fix", "add", "delete", "move"), (ok, fix, add, delete, move)):
            tot[k] += v
        tot["n_truth"] += len(truth)
        tot["n_machine"] += len(machine)
        errors += err
        wrong_keys |= {(img.stem, int(i)) for i in np.flatnonzero(wrong)}
    found = {}
    if review_csv is not None:
        rows = _review_rows(Path(review_csv))
        found = {int(k): sum(1 for r in rows[:k] if r in wrong_keys) for k in ks}
    return LabelDiff(n_images=len(images), n_truth=tot["n_truth"], n_machine=tot["n_machine"], ok=tot["ok"],
                     fix=tot["fix"], add=tot["add"], delete=tot["delete"], n_corners_to_move=tot["move"],
                     tol_px=float(tol_px), corner_median_px=float(np.median(errors)) if errors else float("nan"),
                     review_found=found)
