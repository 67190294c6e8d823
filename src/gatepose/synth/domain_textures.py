"""Procedural textures of the domain-randomised scenes (``gatepose.synth.domain``).

Every texture is named by a key ``"<kind>:<arg>"`` (see :func:`domain_texture`) so a
:class:`~gatepose.synth.render.Scene` stays a small picklable description and the same
key always gives the same pixels. Kinds:

- ``gateprint:<seed>:<ratio_milli>``: the printed face of a gate frame whose outer side
  is ``ratio_milli / 1000`` times its inner side: solid, stripes, checker borders (random
  cell size), AIRR-like corner checkers, two-tone bars, inner/outer edge lines, text and
  logo blocks (``cv2.putText``); mapped once over the whole frame face (see
  :func:`centred`);
- ``marker:<seed>``: an ArUco-like square marker (black border, random bit grid, white margin);
- ``floor:<seed>``: hall floor (concrete/epoxy noise, tape lines, painted markings);
- ``wall:<seed>``: hall wall (bands, doors, banners, noise);
- ``ceiling:<seed>``: ceiling (tiles, beams, dark voids);
- ``banner:<seed>``: a sponsor banner (colour field, text, logo shapes);
- ``bg:<seed>``: a background picture (fractal value noise, gradients, random shapes).

All return (S, S, 3) uint8 sRGB (S = ``size``). Pure functions of the key.
"""

from __future__ import annotations

import colorsys

import numpy as np

from gatepose.synth.noise import value_noise as _value_noise

__all__ = ["DOMAIN_KINDS", "domain_texture", "centred", "random_colour_u8"]

DOMAIN_KINDS = ("gateprint", "marker", "floor", "wall", "ceiling", "banner", "bg")

_WORDS = ("AIRR", "GATE", "RACE", "DRL", "FPV", "START", "FINISH", "TII", "GO", "AI", "DRONE",
          "CUP", "LAP", "2024", "07", "12", "PRO", "X1", "ALPHA", "SPEED")
_FONTS = (0, 1, 2, 3, 4, 6, 7)  # cv2.FONT_HERSHEY_* (5 is the script one: skip)


def random_colour_u8(rng: np.random.Generator, sat=(0.0, 1.0), val=(0.05, 1.0)) -> np.ndarray:
    """A random sRGB colour (3,) uint8 from uniform hue, saturation and value ranges."""
    h = rng.random()
    s = rng.uniform(*sat)
    v = rng.uniform(*val)
    return np.array([round(255 * c) for c in colorsys.hsv_to_rgb(h, s, v)], np.uint8)


def centred(design: np.ndarray) -> np.ndarray:
    """Remap a design drawn as seen from the front (row 0 = top, column 0 = left) so that,
    tiled with ``texture_scale_m`` = the face's side on a face centred at its solid's
    origin, it lands once on the face in that orientation.

    The renderer's box-projection UVs are (y, z) / scale on a gate's front face (gate y
    points left, z up) and texture row 0 is at v = 0; so design row ``r`` must sit at
    texture row ``(S/2 - r) mod S`` and the same for columns.
    """
    s = design.shape[0]
    idx = (s // 2 - np.arange(s)) % s
    return np.ascontiguousarray(design[idx][:, idx])


def _contrast(rng, c: np.ndarray) -> np.ndarray:
    """A colour that stands out from ``c``: its complement, white, black or random."""
    u = rng.random()
    if u < 0.35:
        return np.full(3, 15 if int(c.astype(int).sum()) > 380 else 240, np.uint8)
    if u < 0.6:
        return (255 - c).astype(np.uint8)
    return random_colour_u8(rng)


def _put_text(img, rng, text, box, colour) -> None:
    """Text fitted into ``box`` (x0, y0, x1, y1) of ``img`` (in place, a private canvas)."""
    import cv2

    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    if w < 6 or h < 5:
        return
    font = int(_FONTS[int(rng.integers(len(_FONTS)))])
    thick = int(rng.integers(1, 3))
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, thick)
    scale = min(0.85 * w / max(tw, 1), 0.8 * h / max(th, 1))
    (tw, th), _ = cv2.getTextSize(text, font, scale, thick)
    org = (int(x0 + (w - tw) / 2), int(y0 + (h + th) / 2))
    cv2.putText(img, text, org, font, scale, tuple(int(v) for v in colour), thick, cv2.LINE_AA)


def _checker(shape, cell: float, phase=(0.0, 0.0)) -> np.ndarray:
    y, x = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    return ((np.floor((x + phase[0]) / cell) + np.floor((y + phase[1]) / cell)) % 2).astype(bool)


def _bar_masks(s: int, fw: int):
    """Boolean masks (s, s) of the frame, its four bars and the opening; fw = bar width px."""
    y, x = np.mgrid[0:s, 0:s]
    frame = (x < fw) | (x >= s - fw) | (y < fw) | (y >= s - fw)
    corners = ((x < fw) | (x >= s - fw)) & ((y < fw) | (y >= s - fw))
    return frame, corners


def _gate_print(seed: int, ratio: float, s: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng([seed, 0x6A7E])
    fw = max(2, int(round(s * (1 - 1 / ratio) / 2)))
    base = random_colour_u8(rng, (0.0, 1.0), (0.05, 1.0))
    if rng.random() < 0.3:  # racing-typical saturated colours
        base = random_colour_u8(rng, (0.75, 1.0), (0.5, 1.0))
    second = _contrast(rng, base)
    side = base if rng.random() < 0.6 else random_colour_u8(rng, (0, 0.3), (0.05, 0.7))
    img = np.empty((s, s, 3), np.uint8)
    img[:] = base
    frame, corners = _bar_masks(s, fw)
    style = rng.choice(["solid", "stripes", "checker", "corner_checker", "two_tone"],
                       p=[0.22, 0.16, 0.22, 0.25, 0.15])
    y, x = np.mgrid[0:s, 0:s]
    if style == "stripes":
        period = float(rng.uniform(0.4, 2.0) * fw)
        ang = rng.choice([0.0, np.pi / 4, -np.pi / 4, np.pi / 2])
        m = ((x * np.cos(ang) + y * np.sin(ang)) // (period / 2)) % 2 == 1
        img[m & frame] = second
    elif style == "checker":
        k = int(rng.integers(1, 5))  # cells across the bar width
        m = _checker((s, s), fw / k, tuple(rng.uniform(0, fw, 2))) if rng.random() < 0.3 else \
            _checker((s, s), fw / k)
        band = frame
        if rng.random() < 0.5:  # checker only on the outer part of the bar
            inner_w = int(fw * rng.uniform(0.3, 0.7))
            band = frame & ~((x >= inner_w) & (x < s - inner_w) & (y >= inner_w) & (y < s - inner_w))
        img[m & band] = second
    elif style == "corner_checker":  # AIRR-like: checker blocks at the corners, plain bars
        k = int(rng.integers(2, 5))
        ext = int(fw * rng.uniform(1.0, 2.2))
        blk = (((x < ext) | (x >= s - ext)) & ((y < fw) | (y >= s - fw))) | \
              (((y < ext) | (y >= s - ext)) & ((x < fw) | (x >= s - fw)))
        img[_checker((s, s), fw / k) & blk] = second
        img[~_checker((s, s), fw / k) & blk] = base if rng.random() < 0.5 else 255
    elif style == "two_tone":
        if rng.random() < 0.5:  # inner half / outer half of each bar
            h = int(fw * rng.uniform(0.3, 0.7))
            outer = (x < h) | (x >= s - h) | (y < h) | (y >= s - h)
            img[outer] = second
        else:  # top and bottom bars one colour, sides the other
            img[((y < fw) | (y >= s - fw)) & ~corners] = second
    _print_edges_and_text(img, rng, s, fw, base, second)
    img = img.astype(np.float32)
    grain = (_value_noise(rng, s, 4) - 0.5) * rng.uniform(0, 40)
    shade = 1.0 + (y / s - 0.5) * rng.uniform(-0.25, 0.25)  # soft print/light gradient
    img = np.clip(img * shade[..., None] + grain[..., None], 0, 255).astype(np.uint8)
    inner = ~frame
    img[inner] = side  # the opening: the colour the frame's inner faces show
    if rng.random() < 0.3:
        img = cv2.GaussianBlur(img, (3, 3), 0)
        img[inner] = side
    return img


def _print_edges_and_text(img, rng, s, fw, base, second) -> None:
    import cv2

    if rng.random() < 0.5:  # a line along the inner edge (as on many gates)
        t = int(rng.integers(1, max(2, fw // 4) + 1))
        col = _contrast(rng, base) if rng.random() < 0.5 else np.array([245, 245, 245], np.uint8)
        cv2.rectangle(img, (fw - t, fw - t), (s - fw + t - 1, s - fw + t - 1), tuple(int(v) for v in col), t)
    if rng.random() < 0.35:  # outer edge line
        t = int(rng.integers(1, max(2, fw // 5) + 1))
        cv2.rectangle(img, (0, 0), (s - 1, s - 1), tuple(int(v) for v in _contrast(rng, base)), t)
    if rng.random() < 0.55:  # text blocks on bars
        word = str(_WORDS[int(rng.integers(len(_WORDS)))])
        col = second if rng.random() < 0.5 else _contrast(rng, base)
        bars = [(fw, 0, s - fw, fw), (fw, s - fw, s - fw, s)]
        if rng.random() < 0.3:
            bars = bars[:1] if rng.random() < 0.5 else bars
        for b in bars:
            x0, y0, x1, y1 = b
            cx = (x0 + x1) // 2
            half = int((x1 - x0) * rng.uniform(0.2, 0.45))
            pad = max(1, fw // 8)
            if rng.random() < 0.3:  # a plate behind the text
                cv2.rectangle(img, (cx - half, y0 + pad), (cx + half, y1 - pad), tuple(int(v) for v in base), -1)
            _put_text(img, rng, word, (cx - half, y0 + pad, cx + half, y1 - pad), col)
    if rng.random() < 0.3:  # logos: discs / triangles on the side bars
        col = tuple(int(v) for v in _contrast(rng, base))
        for k in range(int(rng.integers(1, 4))):
            cy = int(rng.uniform(fw * 1.5, s - fw * 1.5))
            cx = fw // 2 if rng.random() < 0.5 else s - fw // 2 - 1
            r = max(2, int(fw * rng.uniform(0.2, 0.42)))
            if rng.random() < 0.5:
                cv2.circle(img, (cx, cy), r, col, -1, cv2.LINE_AA)
            else:
                pts = np.array([[cx, cy - r], [cx - r, cy + r], [cx + r, cy + r]], np.int32)
                cv2.fillPoly(img, [pts], col, cv2.LINE_AA)


def _marker(seed: int, s: int) -> np.ndarray:
    """ArUco-like: white margin, black border cell, n x n random bits (n 4-6)."""
    import cv2

    rng = np.random.default_rng([seed, 0xA1C0])
    n = int(rng.integers(4, 7))
    grid = np.zeros((n + 4, n + 4), np.uint8)
    grid[:] = 255
    grid[1:-1, 1:-1] = 0
    grid[2:-2, 2:-2] = (rng.random((n, n)) < 0.5) * 255
    img = cv2.resize(grid, (s, s), interpolation=cv2.INTER_NEAREST)
    if rng.random() < 0.3:  # a number under it, as on venue markers
        img[int(s * 0.86):, :] = 255
        _put_text(img, rng, str(int(rng.integers(0, 50))), (s // 3, int(s * 0.86), 2 * s // 3, s), (0, 0, 0))
    return np.repeat(img[..., None], 3, axis=2)


def _floor(seed: int, s: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng([seed, 0xF1])
    base = random_colour_u8(rng, (0.0, 0.35), (0.2, 0.95)).astype(np.float32)
    noise = _value_noise(rng, s, 5)
    img = base[None, None] * (0.75 + 0.5 * noise[..., None])
    if rng.random() < 0.4:  # tiles / boards
        n = int(rng.choice([2, 4, 8]))
        y, x = np.mgrid[0:s, 0:s]
        seam = ((x % (s // n)) < 2) | ((y % (s // n)) < 2)
        img[seam] *= 0.7
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(0, 4))):  # tape lines (tile with the texture)
        col = tuple(int(v) for v in random_colour_u8(rng, (0.0, 1.0), (0.6, 1.0)))
        t = int(rng.integers(2, 7))
        p = int(rng.integers(0, s))
        if rng.random() < 0.5:
            cv2.line(img, (p, 0), (p, s - 1), col, t)
        else:
            cv2.line(img, (0, p), (s - 1, p), col, t)
    if rng.random() < 0.4:  # painted marks: circles, arrows
        col = tuple(int(v) for v in random_colour_u8(rng, (0.0, 1.0), (0.6, 1.0)))
        c = tuple(int(v) for v in rng.integers(40, s - 40, 2))
        if rng.random() < 0.5:
            cv2.circle(img, c, int(rng.integers(10, 40)), col, int(rng.integers(2, 6)))
        else:
            cv2.arrowedLine(img, c, (c[0] + int(rng.integers(-40, 40)), c[1] + int(rng.integers(-40, 40))), col, 3)
    return img


def _wall(seed: int, s: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng([seed, 0xA11])
    base = random_colour_u8(rng, (0.0, 0.6), (0.1, 0.9)).astype(np.float32)
    img = base[None, None] * (0.8 + 0.4 * _value_noise(rng, s, 4)[..., None])
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(0, 3))):  # horizontal bands
        col = tuple(int(v) for v in random_colour_u8(rng))
        y0 = int(rng.integers(0, s))
        cv2.rectangle(img, (0, y0), (s - 1, y0 + int(rng.integers(4, 40))), col, -1)
    for _ in range(int(rng.integers(0, 4))):  # doors, windows, signs
        col = tuple(int(v) for v in random_colour_u8(rng))
        x0, y0 = (int(v) for v in rng.integers(0, s - 20, 2))
        w, h = (int(v) for v in rng.integers(10, 90, 2))
        cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), col, -1 if rng.random() < 0.6 else 3)
    return img


def _ceiling(seed: int, s: int) -> np.ndarray:
    rng = np.random.default_rng([seed, 0xCE1])
    base = random_colour_u8(rng, (0.0, 0.4), (0.02, 0.6)).astype(np.float32)
    img = base[None, None] * (0.7 + 0.6 * _value_noise(rng, s, 4)[..., None])
    y, x = np.mgrid[0:s, 0:s]
    n = int(rng.choice([2, 4, 8]))
    if rng.random() < 0.6:  # beams / tile grid
        seam = ((x % (s // n)) < int(rng.integers(2, 10))) | ((y % (s // n)) < 2)
        img[seam] = img[seam] * rng.uniform(0.3, 1.8)
    return np.clip(img, 0, 255).astype(np.uint8)


def _banner(seed: int, s: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng([seed, 0xBA])
    img = np.empty((s, s, 3), np.uint8)
    img[:] = random_colour_u8(rng)
    for k in range(int(rng.integers(1, 4))):
        word = str(_WORDS[int(rng.integers(len(_WORDS)))])
        y0 = int(rng.uniform(0, 0.7) * s)
        _put_text(img, rng, word, (8, y0, s - 8, y0 + int(s * rng.uniform(0.15, 0.3))),
                  _contrast(rng, img[0, 0]))
    if rng.random() < 0.5:
        c = tuple(int(v) for v in rng.integers(30, s - 30, 2))
        cv2.circle(img, c, int(rng.integers(10, 50)), tuple(int(v) for v in random_colour_u8(rng)), -1)
    return img


def _background(seed: int, s: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng([seed, 0xB6])
    c0, c1 = random_colour_u8(rng).astype(np.float32), random_colour_u8(rng).astype(np.float32)
    kind = rng.integers(3)
    if kind == 0:  # fractal noise
        m = _value_noise(rng, s, int(rng.integers(3, 7)))
    elif kind == 1:  # gradient
        y, x = np.mgrid[0:s, 0:s] / s
        a = rng.uniform(0, 2 * np.pi)
        m = (np.cos(a) * x + np.sin(a) * y)
        m = (m - m.min()) / max(float(np.ptp(m)), 1e-6)
    else:  # blobs
        m = (_value_noise(rng, s, 3) > rng.uniform(0.35, 0.65)).astype(np.float32)
    img = np.clip(c0 * (1 - m[..., None]) + c1 * m[..., None], 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(0, 12))):  # random shapes
        col = tuple(int(v) for v in random_colour_u8(rng))
        p = tuple(int(v) for v in rng.integers(0, s, 2))
        r = int(rng.integers(4, s // 4))
        u = rng.random()
        if u < 0.35:
            cv2.circle(img, p, r, col, -1 if rng.random() < 0.5 else int(rng.integers(1, 6)), cv2.LINE_AA)
        elif u < 0.7:
            cv2.rectangle(img, p, (p[0] + r, p[1] + int(rng.integers(4, s // 3))), col,
                          -1 if rng.random() < 0.5 else int(rng.integers(1, 6)))
        else:
            q = tuple(int(v) for v in rng.integers(0, s, 2))
            cv2.line(img, p, q, col, int(rng.integers(1, 8)), cv2.LINE_AA)
    return img


def domain_texture(kind: str, arg: str, size: int) -> np.ndarray:
    """The (size, size, 3) uint8 sRGB texture of ``"<kind>:<arg>"`` (kinds: :data:`DOMAIN_KINDS`).

    Raises ValueError for a malformed argument. Gate prints and markers come remapped by
    :func:`centred` (a face centred on its solid's origin shows them once, upright).
    """
    try:
        parts = [int(p) for p in arg.split(":")]
    except ValueError:
        raise ValueError(f"texture key '{kind}:{arg}' needs integer arguments") from None
    if kind == "gateprint":
        if len(parts) != 2 or not 1000 < parts[1] <= 5000:
            raise ValueError(f"texture key '{kind}:{arg}' must be gateprint:<seed>:<outer/inner x 1000>")
        return centred(_gate_print(parts[0], parts[1] / 1000.0, size))
    if len(parts) != 1:
        raise ValueError(f"texture key '{kind}:{arg}' takes one integer seed")
    seed = parts[0]
    if kind == "marker":
        return centred(_marker(seed, size))
    fn = {"floor": _floor, "wall": _wall, "ceiling": _ceiling, "banner": _banner, "bg": _background}[kind]
    img = fn(seed, size)
    return centred(img) if kind == "banner" else img
