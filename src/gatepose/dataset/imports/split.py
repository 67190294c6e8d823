"""Train/val split by contiguous frame sequences (neighbouring frames are near-duplicates).

The frame number of an image is the last integer in its file stem (``img_57.png`` -> 57).
Images are grouped by folder and by the stem with that number taken out (``img_#``);
within a group, sorted by number, a new sequence starts wherever the number jumps by
more than ``seq_gap``. Images without a number form one sequence per folder. A
sequence is named ``seq-<first>-<last>`` (3-digit numbers; with several groups
``seq-<group>-<first>-<last>``, ``-2``, ``-3`` ... where names repeat), the ``<source>``
of ``<source>__<image>`` names.

Val: a list of sequence indices (0-based, in the order above) or names; ``"none"`` (all
train); or ``"auto"``: the shortest run of last sequences holding at least
:data:`AUTO_VAL_FRACTION` of the images (never all of them). With only one sequence,
``auto`` cuts it: its last 20 % of frames become a sequence of their own (marked
``cut``), the only leak being the frames at the cut.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.errors import ConfigError

__all__ = ["AUTO_VAL_FRACTION", "FrameSequence", "frame_number", "find_sequences", "choose_val",
           "evenly_spaced"]

AUTO_VAL_FRACTION = 0.20


@dataclass(frozen=True)
class FrameSequence:
    """A run of consecutive frames: ``name``, ``first``/``last`` frame number (-1 if none),
    ``items`` (indices into the image list, frame order), ``cut`` (split off a longer run)."""

    name: str
    first: int
    last: int
    items: tuple[int, ...]
    cut: bool = False


def frame_number(path: str | Path) -> int | None:
    """The last integer in the file stem, or None."""
    nums = re.findall(r"\d+", Path(path).stem)
    return int(nums[-1]) if nums else None


def _group_key(path: Path) -> tuple[str, str]:
    stem = path.stem
    m = list(re.finditer(r"\d+", stem))
    template = stem[:m[-1].start()] + "#" + stem[m[-1].end():] if m else "?"
    return str(path.parent), template


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "x"


def _runs(nums: list[int], gap: int) -> list[list[int]]:
    runs: list[list[int]] = []
    for i, n in enumerate(nums):
        if not runs or n - nums[runs[-1][-1]] > gap:
            runs.append([])
        runs[-1].append(i)
    return runs


def find_sequences(paths: Sequence[Path], seq_gap: int = 10) -> list[FrameSequence]:
    """The frame sequences of ``paths`` (see module docstring), in group then frame order."""
    if int(seq_gap) < 0:
        raise ConfigError(f"--seq-gap must be >= 0, got {seq_gap}")
    groups: dict[tuple[str, str], list[int]] = {}
    for i, p in enumerate(paths):
        groups.setdefault(_group_key(Path(p)), []).append(i)
    seqs: list[FrameSequence] = []
    for (folder, template), idx in sorted(groups.items()):
        base = template.split("__", 1)[-1]  # an earlier import's <sequence>__ prefix
        tag = "seq" if len(groups) == 1 else f"seq-{_slug(base.replace('#', ''))}"
        if template == "?":
            seqs.append(FrameSequence(f"{tag}-{_slug(Path(folder).name)}-unnumbered", -1, -1,
                                      tuple(sorted(idx, key=lambda i: str(paths[i])))))
            continue
        idx = sorted(idx, key=lambda i: (frame_number(paths[i]), str(paths[i])))
        nums = [frame_number(paths[i]) for i in idx]
        for run in _runs(nums, int(seq_gap)):
            a, b = nums[run[0]], nums[run[-1]]
            seqs.append(FrameSequence(f"{tag}-{a:03d}-{b:03d}", a, b, tuple(idx[k] for k in run)))
    return _unique_names(seqs)


def _unique_names(seqs: list[FrameSequence]) -> list[FrameSequence]:
    seen: dict[str, int] = {}
    out = []
    for s in seqs:
        k = seen.get(s.name, 0)
        seen[s.name] = k + 1
        out.append(s if k == 0 else replace(s, name=f"{s.name}-{k + 1}"))
    return out


def _cut(seq: FrameSequence, paths: Sequence[Path]) -> list[FrameSequence]:
    n_val = max(1, int(round(len(seq.items) * AUTO_VAL_FRACTION)))
    parts = (seq.items[:-n_val], seq.items[-n_val:])
    out = []
    for items in parts:
        nums = [frame_number(paths[i]) for i in items]
        a, b = (nums[0], nums[-1]) if nums[0] is not None else (-1, -1)
        name = f"seq-{a:03d}-{b:03d}" if a >= 0 else f"{seq.name}-{'ab'[len(out)]}"
        out.append(FrameSequence(name, a, b, items, cut=True))
    return out


def choose_val(seqs: list[FrameSequence], val: str | Sequence[int | str] | None,
               paths: Sequence[Path]) -> tuple[list[FrameSequence], set[int]]:
    """(sequences, indices of the val ones) for the ``val`` choice (see module docstring).

    ``auto`` may cut a lone sequence in two, hence the returned sequence list.
    Raises ConfigError for an unknown index or name, or a choice that leaves no train image.
    """
    if val is None or (isinstance(val, str) and val.strip().lower() == "none"):
        return seqs, set()
    if isinstance(val, str) and val.strip().lower() in ("auto", ""):
        if len(seqs) == 1 and len(seqs[0].items) >= 2:
            seqs = _cut(seqs[0], paths)
            return seqs, {1}
        total, n, chosen = sum(len(s.items) for s in seqs), 0, set()
        for k in range(len(seqs) - 1, 0, -1):
            chosen.add(k)
            n += len(seqs[k].items)
            if n >= AUTO_VAL_FRACTION * total:
                break
        return seqs, chosen
    tokens = [t.strip() for t in val.split(",")] if isinstance(val, str) else [str(t) for t in val]
    names = {s.name: i for i, s in enumerate(seqs)}
    listing = ", ".join(f"{i} {s.name}" for i, s in enumerate(seqs))
    chosen = set()
    for t in (t for t in tokens if t):
        if t.lstrip("-").isdigit():
            i = int(t)
            if not 0 <= i < len(seqs):
                raise ConfigError(f"--val: sequence index {i} out of range ({len(seqs)} sequences: {listing})")
            chosen.add(i)
        elif t in names:
            chosen.add(names[t])
        else:
            raise ConfigError(f"--val: no sequence named {t!r} (sequences: {listing})")
    if len(chosen) == len(seqs):
        raise ConfigError(f"--val: every sequence would be val, none left to train ({listing})")
    return seqs, chosen


def evenly_spaced(n: int, k: int) -> np.ndarray:
    """``k`` indices of ``range(n)`` spread evenly, first and last included (all if k >= n)."""
    if k >= n:
        return np.arange(n)
    if k == 1:
        return np.array([0])
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))
