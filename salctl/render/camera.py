"""How a domain's scenes are filmed (`View`, `VIEWS`) and one environment filmed step by step
(`Recorder`, its frames in a `Track`)."""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from salctl.errors import SalctlError
from salctl.render.gl import renderer_error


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
            raise renderer_error(e) from None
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
