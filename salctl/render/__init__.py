"""Episodes as video: a run's policy at one of its checkpoints, or a scripted solver.

>>> render_run("results.db", RUN_ID, Path("run.mp4"), tasks=("mw/reach-v3",))
>>> render_scripted(("fk/microwave",), Path("solve.gif"), every=3)

Every task is filmed on its own environment and becomes one tile of the video; several tasks
make a grid. Each tile is labelled with its task, its step, the step's reward and a success mark
(filled green once the episode has succeeded, as evaluation counts it).

What a run's video shows. The run's plan is rebuilt from its stored configuration and alignment
IDs, as `salctl.launch.execute_run` does, and the actor's weights come from the checkpoint of the
asked epoch (``checkpoint-EEEE.pt`` in the run directory), ``latest`` being the newest usable one
by the checkpoint manager's fallback policy (`salctl.checkpoints.CheckpointManager`). The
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

The package's rooms: `salctl.render.gl` (headless OpenGL), `salctl.render.camera` (views,
filming one environment), `salctl.render.tiling` (labelled tiles in a grid),
`salctl.render.encoding` (MP4 and GIF) and `salctl.render.films` (what is filmed); every public
name is importable from ``salctl.render``. A training run's clip is composed once, and the same
frames go to the MP4 and to every view that shows it (the TensorBoard log's GIF).

Output: ``.mp4`` through imageio's ffmpeg plugin (the ``imageio-ffmpeg`` package), ``.gif``
through Pillow. The file is written under a temporary name and renamed when complete.
"""

from salctl.render.camera import VIEWS, Frame, Recorder, Track, View
from salctl.render.encoding import DEFAULT_FPS, SUFFIXES, check_output, gif_bytes, write_video
from salctl.render.films import (
    VIDEO_SIZE,
    RenderResult,
    film_actor,
    film_epoch,
    render_run,
    render_scripted,
    video_path,
)
from salctl.render.gl import GL_BACKENDS, headless_gl
from salctl.render.tiling import DEFAULT_SIZE, compose, grid_shape, parse_size

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "GL_BACKENDS",
    "SUFFIXES",
    "VIDEO_SIZE",
    "VIEWS",
    "Frame",
    "Recorder",
    "RenderResult",
    "Track",
    "View",
    "check_output",
    "compose",
    "film_actor",
    "film_epoch",
    "gif_bytes",
    "grid_shape",
    "headless_gl",
    "parse_size",
    "render_run",
    "render_scripted",
    "video_path",
    "write_video",
]
