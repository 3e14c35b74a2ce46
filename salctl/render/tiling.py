"""Tiles into a grid: each task's frame labelled (task, step, reward, success mark) and
laid out with the others', frame by frame (`compose`)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from salctl.errors import SalctlError
from salctl.render.camera import Frame, Track

DEFAULT_SIZE = (320, 240)
"""Width and height of one tile in pixels (both multiples of 16, as video encoders like)."""


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` -> ``(320, 240)``, each at least 16 pixels."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else None
    except ValueError:
        size = None
    if size is None or min(size) < 16 or max(size) > 4096:
        raise SalctlError(f"size {text!r} must be WIDTHxHEIGHT in pixels, 16 to 4096 each, e.g. 320x240")
    return size


def grid_shape(n: int, cols: int | None = None) -> tuple[int, int]:
    """Rows and columns of a grid of ``n`` tiles: ``cols`` columns, or the squarest grid at
    least as wide as it is high."""
    cols = min(n, cols) if cols else math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # a Pillow without FreeType: its one bitmap font
        return ImageFont.load_default()


def _label(img: np.ndarray, key: str, f: Frame, episodes: int, font) -> np.ndarray:
    """The tile with a band at its top: task key (and episode), step, reward, success mark."""
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    size = getattr(font, "size", 10)
    band = min(h, 2 * (size + 3) + 4)
    out = img.copy()
    out[:band] = (out[:band] * 0.35).astype(np.uint8)
    pil = Image.fromarray(out)
    draw = ImageDraw.Draw(pil)
    title = key if episodes == 1 else f"{key}  ep {f.episode + 1}/{episodes}"
    reward = "-" if f.reward is None else f"{f.reward:.2f}"
    draw.text((4, 2), title, fill=(255, 255, 255), font=font)
    draw.text((4, 2 + size + 3), f"step {f.step}  r {reward}", fill=(220, 220, 220), font=font)
    # The success mark: a filled green disc with a tick once solved, an empty ring before.
    d = band - 8
    x0, y0 = w - d - 4, 4
    if f.solved:
        draw.ellipse((x0, y0, x0 + d, y0 + d), fill=(40, 180, 70))
        tick = [(x0 + 0.25 * d, y0 + 0.52 * d), (x0 + 0.43 * d, y0 + 0.72 * d),
                (x0 + 0.77 * d, y0 + 0.3 * d)]
        draw.line(tick, fill=(255, 255, 255), width=max(2, d // 8))
    else:
        draw.ellipse((x0, y0, x0 + d, y0 + d), outline=(150, 150, 150), width=max(1, d // 12))
    return np.asarray(pil)


def compose(tracks: Sequence[Track], cols: int | None = None) -> Iterator[np.ndarray]:
    """The video's frames: frame ``i`` of every track, labelled, as one grid (row-major, in the
    tracks' order; a track with fewer frames holds its last; empty cells black). The grid's
    width and height are rounded up to even numbers (the MP4 pixel format needs them so)."""
    if not tracks:
        return
    th, tw = tracks[0].height, tracks[0].width
    rows, cols = grid_shape(len(tracks), cols)
    height, width = rows * th, cols * tw
    font = _font(max(9, min(th, tw) // 18))
    n = max(len(t.frames) for t in tracks)
    for i in range(n):
        grid = np.zeros((height + height % 2, width + width % 2, 3), np.uint8)
        for k, t in enumerate(tracks):
            j = min(i, len(t.frames) - 1)
            r, c = divmod(k, cols)
            grid[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = _label(
                t.image(j), t.key, t.frames[j], t.episodes, font)
        yield grid


LABEL_COLOURS = np.array([[255, 255, 255], [220, 220, 220], [150, 150, 150], [40, 180, 70],
                           [0, 0, 0]], np.uint8)
"""The colours `_label` draws with (text, ring, success mark, background)."""
