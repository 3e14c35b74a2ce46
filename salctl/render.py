"""Episodes as video: a run's policy at one of its checkpoints, or a scripted solver.

>>> render_run("results.db", RUN_ID, Path("run.mp4"), tasks=("mw/reach-v3",))
>>> render_scripted(("fk/microwave",), Path("solve.gif"), every=3)

Every task is filmed on its own environment and becomes one tile of the video; several tasks
make a grid. Each tile is labelled with its task, its step, the step's reward and a success mark
(filled green once the episode has succeeded, as evaluation counts it).

What a run's video shows. The run's plan is rebuilt from its stored configuration and alignment
IDs, as `salctl.launch.execute_run` does, and the actor's weights come from the checkpoint of the
asked epoch (``checkpoint-EEEE.pt`` in the run directory, `salctl.training.checkpoints`). The
episodes are those of that epoch's evaluation: `salctl.evaluation.evaluate_units` runs them on the
filmed environments with the deterministic action ``tanh(mean)`` (whatever the run's
``eval_deterministic``), the same reset seeds and goals, so the video acts exactly as a
deterministic evaluation does (salctl/evaluation.py). Unlike the evaluation it does not stop
at the first success: each episode runs for ``steps`` steps (default the run's episode
length). A scripted video drives `salctl.envs.scripted.run_episode` with the task's
solver (`salctl.envs.scripted_policy`), episode ``e`` reset with seed ``seed + e``.

Cameras are per domain, in `VIEWS` (the domain registry has no field for how a domain is filmed):
Meta-World's own ``corner`` camera, the kitchen a free camera on the arm, the cabinets, the
microwave and the burners. A domain without an entry (a plugin) is filmed from a free camera
framed on its model, unless its module (`salctl.envs.registry.Domain.module`) defines a
`View` named ``VIEW``.

Headless rendering. MuJoCo picks its OpenGL backend once, when it is imported, from
``$MUJOCO_GL``. `headless_gl` sets it, when unset and before MuJoCo is imported in this process,
to the first of EGL and OSMesa that can make a context (each tried in a child process). Every
renderer is closed explicitly (an unclosed one prints errors when it is collected at exit).

Output: ``.mp4`` through imageio's ffmpeg plugin (the ``imageio-ffmpeg`` package), ``.gif``
through Pillow. The file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from salctl.errors import SalctlError

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "GL_BACKENDS",
    "SUFFIXES",
    "VIEWS",
    "RenderResult",
    "Track",
    "View",
    "check_output",
    "compose",
    "film_actor",
    "film_epoch",
    "grid_shape",
    "headless_gl",
    "parse_size",
    "render_run",
    "render_scripted",
    "video_path",
    "write_video",
]

SUFFIXES = (".mp4", ".gif")
"""Output formats, by file suffix."""
DEFAULT_SIZE = (320, 240)
"""Width and height of one tile in pixels (both multiples of 16, as video encoders like)."""
DEFAULT_FPS = 25.0
"""Frames per second of the video (a Meta-World step is 12.5 ms of simulation, a kitchen step
80 ms: no one rate is real time for both)."""
GL_BACKENDS = ("egl", "osmesa")
"""Headless OpenGL backends of MuJoCo, in the order `headless_gl` tries them."""


@dataclass(frozen=True)
class View:
    """How a domain's scenes are filmed: a named camera of the model, or a free camera."""

    camera: str | None = None
    """A camera of the model by name (then the free-camera fields are unused)."""
    lookat: tuple[float, float, float] | None = None
    """Free camera: the point looked at (None: the model's centre, ``model.stat.center``)."""
    distance: float | None = None
    """Free camera: distance from ``lookat`` in m (None: 1.5 x ``model.stat.extent``)."""
    azimuth: float = 90.0
    """Free camera: degrees about world z (90 looks along +y)."""
    elevation: float = -25.0
    """Free camera: degrees above the horizon (negative looks down)."""
    turn: int = 0
    """Quarter turns (counter-clockwise, `numpy.rot90`) applied to each image."""
    shadow_lights: tuple[int, ...] | None = None
    """Model lights that cast shadows (None: as the model says). Each shadow-casting light is
    one more pass over the scene; on a CPU renderer that is most of a frame's cost."""
    samples: int = 2
    """Multisampling of the offscreen buffer (the model's ``offsamples`` while rendering)."""


VIEWS: dict[str, View] = {
    # Meta-World's "corner" camera shows the arm, the table and the task's object. Its image y
    # axis points down in the world (metaworld/assets/objects/assets/xyz_base.xml: xyaxes
    # "-1 1 0 -0.2 -0.2 -1"), so its images come out upside down and are turned half a turn.
    # Its one shadow-casting light is kept.
    "mw": View(camera="corner", turn=2),
    # The kitchen: the Franka arm from the front and a little to its right, with the hinge and
    # slide cabinets, the light switch and the burner knobs above the counter, the microwave on
    # the left and the kettle on the burners. Of the model's four shadow-casting lights only the
    # one from behind the counter keeps its shadows (all four cost about four times as much).
    "fk": View(lookat=(-0.3, 0.5, 2.2), distance=2.6, azimuth=75.0, elevation=-22.0,
               shadow_lights=(2,)),
}
"""How each domain is filmed, keyed by domain name (`salctl.envs.registry.DOMAINS`)."""


# ---- headless OpenGL --------------------------------------------------------------------------

_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"


def _probe(backend: str) -> str | None:
    """Why MuJoCo cannot make an OpenGL context with ``backend`` (None: it can), tried in a
    child process: MuJoCo fixes its backend when it is imported."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"{type(e).__name__}: {e}"
    if done.returncode == 0:
        return None
    lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {done.returncode}"


def headless_gl(probe: Callable[[str], str | None] = _probe) -> str:
    """The OpenGL backend MuJoCo renders with in this process.

    ``$MUJOCO_GL`` when set. Otherwise, when MuJoCo is not imported yet, the first backend of
    `GL_BACKENDS` that ``probe`` finds working is written to ``$MUJOCO_GL`` (so MuJoCo, imported
    later, uses it); none working is one `SalctlError` line. When MuJoCo was imported with
    ``$MUJOCO_GL`` unset, its backend is already fixed (GLFW, which needs a display): that is
    returned, and a renderer that fails says how to choose another.
    """
    given = os.environ.get("MUJOCO_GL", "").strip().lower()
    if given:
        return given
    if "mujoco" in sys.modules:
        return "glfw"
    why = {}
    for backend in GL_BACKENDS:
        why[backend] = probe(backend)
        if why[backend] is None:
            os.environ["MUJOCO_GL"] = backend
            return backend
    tried = "; ".join(f"{b}: {w}" for b, w in why.items())
    raise SalctlError(
        f"no way to render headless ({tried}); install EGL (libegl1) or OSMesa (libosmesa6), "
        "or set MUJOCO_GL to a backend that works here"
    )


def _renderer_error(e: Exception) -> SalctlError:
    backend = os.environ.get("MUJOCO_GL") or "glfw (MuJoCo's default)"
    text = str(e).strip().splitlines()
    return SalctlError(
        f"MuJoCo cannot render with MUJOCO_GL={backend} ({type(e).__name__}"
        f"{': ' + text[0] if text else ''}); set MUJOCO_GL=egl or MUJOCO_GL=osmesa before "
        "salctl starts, with EGL (libegl1) or OSMesa (libosmesa6) installed"
    )


# ---- filming one environment ------------------------------------------------------------------


def _plugin_view(domain: str) -> View:
    """A plugin domain's camera: its module's ``VIEW``, else a free camera on its model."""
    from salctl.envs.registry import DOMAINS

    spec = DOMAINS.get(domain)
    view = getattr(spec.load(), "VIEW", None) if spec is not None else None
    return view if isinstance(view, View) else View()


def _sim(env) -> tuple[Any, Any]:
    """The MuJoCo model and data of ``env`` (the kitchen's own, Meta-World's ``raw`` env, or a
    plugin's ``unwrapped``)."""
    for obj in (env, getattr(env, "raw", None), getattr(env, "unwrapped", None)):
        if obj is not None and hasattr(obj, "model") and hasattr(obj, "data"):
            return obj.model, obj.data
    raise SalctlError(f"environment {type(env).__name__} exposes no MuJoCo model to render")


@dataclass
class Frame:
    """One filmed step of one task: its image (zlib-compressed RGB) and what the label says."""

    episode: int
    """Episode index, from 0."""
    step: int
    """Steps taken in the episode (0: the reset state)."""
    reward: float | None
    """The step's reward (None at reset)."""
    solved: bool
    """Whether ``info["success"]`` has been 1 at some step of the episode so far."""
    pixels: bytes


@dataclass
class Track:
    """The filmed episodes of one task."""

    key: str
    width: int
    height: int
    episodes: int
    frames: list[Frame] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    """Each episode's return: the sum of its rewards over the steps it ran."""
    render_s: float = 0.0
    """Seconds spent rendering its frames (scene update, drawing, reading the pixels)."""

    def image(self, i: int) -> np.ndarray:
        """Frame ``i``'s pixels, ``[height, width, 3]`` uint8."""
        raw = zlib.decompress(self.frames[i].pixels)
        return np.frombuffer(raw, np.uint8).reshape(self.height, self.width, 3)

    @property
    def successes(self) -> int:
        """Episodes that succeeded at some step."""
        last: dict[int, bool] = {}
        for f in self.frames:
            last[f.episode] = f.solved
        return sum(last.values())

    @property
    def seconds_per_frame(self) -> float:
        return self.render_s / max(len(self.frames), 1)


class Recorder:
    """``env`` filmed: every ``every``-th step of each episode (its reset state and its last
    step too) becomes a `Frame` of ``track``. Acts as the environment for whoever steps it
    (``reset``/``step``); `close` closes the renderer and the environment."""

    def __init__(self, env, domain: str, track: Track, every: int = 1,
                 last_step: int | None = None):
        import mujoco

        self.env, self.track, self.every, self.last_step = env, track, max(1, int(every)), last_step
        self.view = VIEWS.get(domain) or _plugin_view(domain)
        self.model, self.data = _sim(env)
        m = self.model
        if self.view.camera is not None and mujoco.mj_name2id(
                m, mujoco.mjtObj.mjOBJ_CAMERA, self.view.camera) < 0:
            raise SalctlError(f"domain {domain!r}: its model has no camera {self.view.camera!r}")
        # The offscreen buffer just the tile's size (the kitchen asks for 2560 x 1920, 8 samples).
        vis = m.vis
        saved = (vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples)
        vis.global_.offwidth, vis.global_.offheight = track.width, track.height
        vis.quality.offsamples = self.view.samples
        try:
            self._renderer = mujoco.Renderer(m, track.height, track.width)
        except Exception as e:  # the GL backend's own errors: one line saying how to fix it
            raise _renderer_error(e) from None
        finally:
            vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = saved
        if self.view.camera is not None:
            self._camera: Any = self.view.camera
        else:
            cam = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(m, cam)
            if self.view.lookat is not None:
                cam.lookat[:] = self.view.lookat
            cam.distance = (self.view.distance if self.view.distance is not None
                            else 1.5 * float(m.stat.extent))
            cam.azimuth, cam.elevation = self.view.azimuth, self.view.elevation
            self._camera = cam
        self._episode, self._step, self._solved = -1, 0, False

    def _film(self, reward: float | None) -> None:
        t0 = time.perf_counter()
        r = self._renderer
        r.update_scene(self.data, camera=self._camera)
        shadows = self.view.shadow_lights
        if shadows is not None:
            index = 0  # model light index; the headlight, when on, is a scene light too
            for i in range(r.scene.nlight):
                light = r.scene.lights[i]
                if not light.headlight:
                    light.castshadow = int(index in shadows)
                    index += 1
        img = r.render()
        if self.view.turn % 4:
            img = np.rot90(img, self.view.turn)
        pixels = zlib.compress(np.ascontiguousarray(img).tobytes(), 1)
        self.track.render_s += time.perf_counter() - t0
        self.track.frames.append(Frame(self._episode, self._step, reward, self._solved, pixels))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._episode += 1
        self._step, self._solved = 0, bool(float(info.get("success", 0.0)) > 0)
        self.track.returns.append(0.0)
        self._film(None)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._step += 1
        self._solved |= float(info["success"]) > 0
        self.track.returns[-1] += float(reward)
        if (self._step % self.every == 0 or terminated or truncated
                or self._step == self.last_step):
            self._film(float(reward))
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        renderer, self._renderer = getattr(self, "_renderer", None), None
        if renderer is not None:
            renderer.close()
        self.env.close()


# ---- the video --------------------------------------------------------------------------------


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


_LABEL_COLOURS = np.array([[255, 255, 255], [220, 220, 220], [150, 150, 150], [40, 180, 70],
                           [0, 0, 0]], np.uint8)
"""The colours `_label` draws with (text, ring, success mark, background)."""


def _gif_palette(first: np.ndarray):
    """A 256-colour palette (a Pillow ``P`` image) for a GIF: the first frame's colours by
    median cut, with the label's colours weighted in so that each gets an entry."""
    from PIL import Image

    pixels = first.reshape(-1, 3)
    share = max(1, pixels.shape[0] // 40)
    sample = np.concatenate([pixels, np.repeat(_LABEL_COLOURS, share, axis=0)])
    return Image.fromarray(sample[None]).quantize(256, Image.Quantize.MEDIANCUT)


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
            from PIL import Image

            # One palette for every frame, no dithering: what does not move keeps its exact
            # pixels from frame to frame, so the GIF stores only the changed part of each.
            images: list[Any] = []
            palette = None
            for f in frames:
                if palette is None:
                    palette = _gif_palette(f)
                images.append(Image.fromarray(f).quantize(palette=palette,
                                                          dither=Image.Dither.NONE))
            count = len(images)
            if count:
                images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                               duration=max(20, round(1000 / fps)), loop=0, optimize=True)
        if count == 0:
            raise SalctlError(f"nothing to write to {out}: no frames were filmed")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return count


@dataclass(frozen=True)
class RenderResult:
    """What a render wrote."""

    out: str
    frames: int
    width: int
    height: int
    tasks: tuple[str, ...]
    episodes: int
    successes: dict[str, int]
    """Episodes of each task that succeeded at some step."""
    returns: dict[str, list[float]]
    """Each task's episode returns (summed over every step filmed or not)."""
    seconds_per_frame: dict[str, float]
    """Mean seconds to render one tile frame, per domain."""
    epoch: int | None = None
    """The run's checkpoint epoch (None: scripted)."""

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _finish(tracks: list[Track], out: Path, fps: float, cols: int | None,
            epoch: int | None) -> RenderResult:
    count = write_video(compose(tracks, cols), out, fps)
    rows, ncols = grid_shape(len(tracks), cols)
    per: dict[str, list[Track]] = {}
    for t in tracks:
        per.setdefault(t.key.split("/", 1)[0], []).append(t)
    spf = {d: sum(t.render_s for t in ts) / max(sum(len(t.frames) for t in ts), 1)
           for d, ts in per.items()}
    w, h = ncols * tracks[0].width, rows * tracks[0].height
    return RenderResult(str(out), count, w + w % 2, h + h % 2, tuple(t.key for t in tracks),
                        tracks[0].episodes, {t.key: t.successes for t in tracks},
                        {t.key: list(t.returns) for t in tracks}, spf, epoch)


def _keys(keys: str | Sequence[str] | None) -> list[str]:
    """Task keys as asked, in order: a comma-separated string or a list."""
    if keys is None:
        return []
    items = keys.split(",") if isinstance(keys, str) else list(keys)
    return [k.strip() for k in items if k.strip()]


def _check_common(episodes: int, steps: int | None, every: int) -> None:
    if episodes < 1 or every < 1 or (steps is not None and steps < 1):
        raise SalctlError("--episodes, --steps and --every must be at least 1")


# ---- a scripted solver ------------------------------------------------------------------------


def render_scripted(
    keys: str | Sequence[str], out: Path, *, episodes: int = 1, steps: int | None = None,
    every: int = 1, size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS,
    cols: int | None = None, seed: int = 0, notice: Callable[[str], None] | None = None,
) -> RenderResult:
    """Film the scripted solver of each task of ``keys`` (`salctl.envs.scripted_policy`) for
    ``episodes`` episodes of ``steps`` steps (default the domain's episode length), episode
    ``e`` reset with seed ``seed + e``, and write them to ``out`` as one grid."""
    from salctl.envs.registry import get_domain, parse_task_keys

    out = check_output(out)
    _check_common(episodes, steps, every)
    ordered = _keys(keys)
    if not ordered:
        raise SalctlError("--scripted needs task keys, e.g. --scripted fk/microwave")
    parse_task_keys(",".join(ordered))  # one line naming the valid domains or tasks
    headless_gl()
    from salctl.envs import make_env, scripted_policy
    from salctl.envs.scripted import run_episode

    tracks = []
    for key in ordered:
        domain, task = key.split("/", 1)
        length = steps or get_domain(domain).max_episode_steps
        policy = scripted_policy(domain, task)
        track = Track(key, size[0], size[1], episodes)
        env = make_env(domain, task, seed=seed, max_episode_steps=length)
        try:
            rec = Recorder(env, domain, track, every, length)
        except BaseException:
            env.close()
            raise
        try:
            for e in range(episodes):
                if notice:
                    notice(f"{key}: scripted episode {e + 1}/{episodes}")
                with warnings.catch_warnings():
                    # Meta-World's own policies warn that their gains exceed the action range.
                    warnings.filterwarnings("ignore", "Constant\\(s\\) may be too high")
                    run_episode(rec, policy.get_action, seed + e)
        finally:
            rec.close()
        tracks.append(track)
    return _finish(tracks, out, fps, cols, None)


# ---- a policy ---------------------------------------------------------------------------------


def film_actor(
    actor, specs: Sequence, cfg, epoch: int, keys: Sequence[str], *, episodes: int = 1,
    steps: int | None = None, every: int = 1, size: tuple[int, int] = DEFAULT_SIZE,
    notice: Callable[[str], None] | None = None,
) -> list[Track]:
    """Film evaluation episodes ``0 .. episodes - 1`` of ``epoch`` of ``actor`` (an
    `salctl.networks.Actor` on the CPU, of a run with domain specs ``specs`` and `RunConfig`
    ``cfg``) on each task of ``keys``, acting deterministically, ``steps`` steps each (default
    the run's episode length): one `Track` per task. Only its own environments and the
    evaluation's seeds are used, so filming changes nothing of a run that films."""
    from salctl.evaluation import EvalSchedule, evaluate_units, open_envs, task_units

    longest = max(s.max_episode_steps for s in specs)
    sched = EvalSchedule(seed=cfg.seed, epoch=epoch, episodes=episodes,
                         max_episode_steps=steps or longest,
                         goals=cfg.train.eval_goals, deterministic=True, stop_at_success=False,
                         keep_states=0)
    units = {specs[u.domain_index].task_keys[u.task_index]: u
             for u in task_units(specs, episodes)}
    tracks = []
    for key in keys:
        unit = units[key]
        env = open_envs(specs, [unit], cfg.seed)[(unit.domain_index, unit.task_index)]
        length = min(steps or longest, specs[unit.domain_index].max_episode_steps)
        track = Track(key, size[0], size[1], episodes)
        try:
            rec = Recorder(env, key.split("/", 1)[0], track, every, length)
        except BaseException:
            env.close()
            raise
        try:
            if notice:
                notice(f"{key}: epoch {epoch}, {episodes} episode(s) of {length} steps")
            evaluate_units(actor, specs, [unit],
                           {(unit.domain_index, unit.task_index): rec}, sched)
        finally:
            rec.close()
        tracks.append(track)
    return tracks


VIDEO_SIZE = (160, 128)
"""Tile size of the clips a run films while it trains (``train.video_every``)."""


def video_path(run_dir: Path, epoch: int, domain: str) -> Path:
    """Where a training run keeps its clip of ``domain`` at ``epoch``."""
    return Path(run_dir) / f"video-{epoch:04d}-{domain}.mp4"


def film_epoch(actor, specs: Sequence, cfg, epoch: int, run_dir: Path) -> list[tuple[Path, dict]]:
    """The clips of a training run's ``epoch`` (``train.video_every``): for each domain, one
    episode of ``train.video_steps`` steps of each of its tasks, every second step a frame, in
    one grid written to `video_path`. Returns each clip's path and meta (domain, tasks, frames,
    successes, returns, seconds per frame)."""
    out = []
    for s in specs:
        tracks = film_actor(actor, specs, cfg, epoch, list(s.task_keys), episodes=1,
                            steps=cfg.train.video_steps, every=2, size=VIDEO_SIZE)
        res = _finish(tracks, video_path(run_dir, epoch, s.name), DEFAULT_FPS, None, epoch)
        out.append((Path(res.out), {"domain": s.name, "tasks": list(res.tasks),
                                    "frames": res.frames, "successes": res.successes,
                                    "returns": {k: v[0] for k, v in res.returns.items()},
                                    "seconds_per_frame": res.seconds_per_frame[s.name]}))
    return out


# ---- a run ------------------------------------------------------------------------------------


def _checkpoint(run_id: str, run_dir: Path, epoch: str | int,
                status: str | None = None) -> tuple[Path, int]:
    """The checkpoint of ``epoch`` (``latest``: the newest) in ``run_dir``, intact. A run of
    ``status`` completed without checkpoints there has them elsewhere (resuming would not
    bring them back), a run of any other status can be resumed to write them."""
    from salctl.checkpoints import check_digest, checkpoints, digest_path
    from salctl.status import RunStatus

    kept = checkpoints(run_dir)
    have = {int(p.stem.rsplit("-", 1)[1]): p for p in kept}
    if not have and status == RunStatus.COMPLETED:
        raise SalctlError(
            f"run {run_id} is completed but its checkpoints are not in {run_dir} (copied or "
            "committed without them?): render it where its run directory is"
        )
    if not have:
        raise SalctlError(
            f"run {run_id} has no checkpoint in {run_dir} (one is written after each epoch): "
            f"train or resume it first (`salctl runs resume {run_id}`)"
        )
    listed = ", ".join(map(str, sorted(have)))
    if str(epoch).strip().lower() == "latest":
        n = max(have)
    else:
        try:
            n = int(str(epoch))
        except ValueError:
            raise SalctlError(f"--epoch {epoch!r} must be an epoch number or latest") from None
        if n not in have:
            raise SalctlError(
                f"run {run_id} has no checkpoint of epoch {n}; its checkpoints are of epoch(s) "
                f"{listed} (only the newest two are kept): pass --epoch {max(have)} or latest"
            )
    damage = check_digest(have[n], digest_path(have[n]))
    if damage is not None:
        raise SalctlError(f"checkpoint {have[n].name} of run {run_id} is damaged ({damage}); "
                          f"its checkpoints are of epoch(s) {listed}: pass another --epoch")
    return have[n], n


def _open_db(db_url: str):
    from salctl.db import ResultsDB

    if "://" not in db_url and not Path(db_url).expanduser().exists():
        raise SalctlError(f"no results database {db_url}; pass --db with the run's database")
    return ResultsDB(db_url, read_only=True)


def render_run(
    db_url: str, run_id: str, out: Path, *, epoch: str | int = "latest",
    tasks: str | Sequence[str] | None = None, episodes: int = 1, steps: int | None = None,
    every: int = 1, size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS,
    cols: int | None = None, notice: Callable[[str], None] | None = None,
) -> RenderResult:
    """Film evaluation episodes ``0 .. episodes - 1`` of ``epoch`` of run ``run_id`` for each of
    ``tasks`` (default all the run's tasks) and write them to ``out`` as one grid (the module
    docstring says what is acted and how)."""
    import torch

    from salctl.config import RunConfig
    from salctl.envs.registry import parse_task_keys
    from salctl.networks import Actor
    from salctl.plan import plan_run

    out = check_output(out)
    _check_common(episodes, steps, every)
    from salctl.runids import resolve_run_id

    with _open_db(db_url) as store:
        run_id = resolve_run_id(store, run_id, db_url)
        row = store.get_run(run_id)
    cfg = RunConfig.from_dict(row["config"])
    plan = plan_run(cfg, "cpu", alignment_ids=row["alignment_ids"])
    keys = _keys(tasks) or list(plan.task_keys)
    parse_task_keys(",".join(keys))  # one line naming the valid domains or tasks
    missing = [k for k in keys if k not in plan.task_keys]
    if missing:
        raise SalctlError(
            f"run {run_id} did not train {', '.join(missing)}; its tasks: "
            f"{', '.join(plan.task_keys)} (pass --tasks with some of them)"
        )
    path, n = _checkpoint(run_id, Path(row["run_dir"]), epoch, row["status"])
    headless_gl()

    specs = list(plan.domains)
    cfg = plan.config
    actor = Actor(specs, plan.num_ids, cfg.arch, cfg.net, torch.Generator().manual_seed(0))
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
        actor.load_state_dict(state["learner"]["actor"])
    except Exception as e:
        raise SalctlError(f"checkpoint {path.name} of run {run_id} could not be loaded "
                          f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    actor.eval().requires_grad_(False)
    tracks = film_actor(actor, specs, cfg, n, keys, episodes=episodes, steps=steps, every=every,
                        size=size, notice=notice)
    return _finish(tracks, out, fps, cols, n)
