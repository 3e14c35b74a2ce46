"""Frames to a file: ``.mp4`` through imageio's ffmpeg plugin (the ``imageio-ffmpeg`` package),
``.gif`` through Pillow, each written under a temporary name and renamed when complete; and the
same GIF as bytes, for a view that shows a clip (`gif_bytes`)."""

from __future__ import annotations

import io
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from salctl.errors import SalctlError
from salctl.render.tiling import LABEL_COLOURS

SUFFIXES = (".mp4", ".gif")
"""Output formats, by file suffix."""
DEFAULT_FPS = 25.0
"""Frames per second of the video (a Meta-World step is 12.5 ms of simulation, a kitchen step
80 ms: no one rate is real time for both)."""


def check_output(out: Path) -> Path:
    """``out`` if its suffix is one of `SUFFIXES`, else one `SalctlError` line."""
    out = Path(out)
    if out.suffix.lower() not in SUFFIXES:
        raise SalctlError(
            f"output {out} must end in .mp4 or .gif (got {out.suffix or 'no suffix'}); "
            "pass e.g. --out episode.mp4"
        )
    if out.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise SalctlError(
                f"writing {out.name} needs the imageio-ffmpeg package: "
                "pip install imageio-ffmpeg, or write a .gif"
            ) from None
    return out


def _gif_palette(first: np.ndarray):
    """A 256-colour palette (a Pillow ``P`` image) for a GIF: the first frame's colours by
    median cut, with the label's colours weighted in so that each gets an entry."""
    from PIL import Image

    pixels = first.reshape(-1, 3)
    share = max(1, pixels.shape[0] // 40)
    sample = np.concatenate([pixels, np.repeat(LABEL_COLOURS, share, axis=0)])
    return Image.fromarray(sample[None]).quantize(256, Image.Quantize.MEDIANCUT)


def _write_gif(frames: Iterable[np.ndarray], target, fps: float) -> int:
    """Write ``frames`` as an animated GIF to ``target`` (a path or a binary file); returns the
    frame count (nothing is written for none)."""
    from PIL import Image

    # One palette for every frame, no dithering: what does not move keeps its exact
    # pixels from frame to frame, so the GIF stores only the changed part of each.
    images: list[Any] = []
    palette = None
    for f in frames:
        if palette is None:
            palette = _gif_palette(f)
        images.append(Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE))
    if images:
        images[0].save(target, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(20, round(1000 / fps)), loop=0, optimize=True)
    return len(images)


def gif_bytes(frames: Sequence[np.ndarray], fps: float = DEFAULT_FPS) -> bytes:
    """``frames`` as the bytes of the animated GIF `write_video` writes to a ``.gif``."""
    buf = io.BytesIO()
    _write_gif(frames, buf, fps)
    return buf.getvalue()


def write_video(frames: Iterator[np.ndarray], out: Path, fps: float = DEFAULT_FPS) -> int:
    """Write ``frames`` to ``out`` (MP4 or GIF by its suffix); returns the frame count. The file
    appears only when complete (written under a temporary name first)."""
    out = check_output(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")
    count = 0
    try:
        if out.suffix.lower() == ".mp4":
            import imageio.v2 as imageio

            writer = imageio.get_writer(
                str(tmp), format="FFMPEG", mode="I", fps=fps, codec="libx264",
                pixelformat="yuv420p", quality=7, macro_block_size=2, ffmpeg_log_level="error",
            )
            try:
                for frame in frames:
                    writer.append_data(frame)
                    count += 1
            finally:
                writer.close()
        else:
            count = _write_gif(frames, tmp, fps)
        if count == 0:
            raise SalctlError(f"nothing to write to {out}: no frames were filmed")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return count
