"""A contact sheet of a rendered scenes folder (``gatepose synth scenes`` output): a grid
of small frames with their labels drawn (corners green v=2 / orange v=1, boxes blue)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["contact_sheet"]


def contact_sheet(scenes_dir: str | Path, out_png: str | Path, indices=range(16), cols: int = 4,
                  tile_wh: tuple = (160, 120), labels: bool = True, colour_bits: int = 8) -> Path:
    """Write a PNG grid of the items ``indices`` of ``scenes_dir``, each resized to
    ``tile_wh`` (w, h) px, ``cols`` per row; returns the path. Labels come from each
    item's NPZ (``corners_px``, ``visibility``, ``box_xyxy``, ``labelled``).
    ``colour_bits`` < 8 posterises the frames (a much smaller PNG for docs)."""
    import cv2

    from gatepose.atomic import atomic_write_bytes
    from gatepose.synth.scenes import item_paths

    tw, th = int(tile_wh[0]), int(tile_wh[1])
    tiles = []
    for i in indices:
        p = item_paths(scenes_dir, int(i))
        img = cv2.imread(str(p["image"]))
        if img is None:
            raise FileNotFoundError(f"{p['image']}: not a readable image")
        sx, sy = tw / img.shape[1], th / img.shape[0]
        img = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
        if colour_bits < 8:
            step = 1 << (8 - int(colour_bits))
            img = (img // step * step + step // 2).astype(np.uint8)
        if labels:
            with np.load(p["npz"]) as z:
                for g in np.nonzero(z["labelled"])[0]:
                    b = z["box_xyxy"][g]
                    cv2.rectangle(img, (int(b[0] * sx), int(b[1] * sy)), (int(b[2] * sx), int(b[3] * sy)),
                                  (255, 80, 0), 1)
                    for (x, y), v in zip(z["corners_px"][g], z["visibility"][g]):
                        if v > 0:
                            cv2.circle(img, (int(round(x * sx)), int(round(y * sy))), 2,
                                       (0, 230, 0) if v == 2 else (0, 140, 255), -1)
        tiles.append(img)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.concatenate([np.concatenate(tiles[r:r + cols], axis=1) for r in range(0, len(tiles), cols)], axis=0)
    ok, buf = cv2.imencode(".png", grid, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise ValueError("PNG encoding failed")
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buf.tobytes())
    return out
