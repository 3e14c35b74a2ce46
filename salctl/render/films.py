"""What is filmed: a scripted solver (`render_scripted`), a policy (`film_actor`), a training
run's clips (`film_epoch`) and a stored run at one of its checkpoints (`render_run`)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from salctl.errors import SalctlError
from salctl.render.camera import Recorder, Track
from salctl.render.encoding import DEFAULT_FPS, check_output, write_video
from salctl.render.gl import headless_gl
from salctl.render.tiling import DEFAULT_SIZE, compose, grid_shape
from salctl.seeds import eval_by_place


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
            epoch: int | None, clips: Sequence[Callable] = (), domain: str = "") -> RenderResult:
    """Write ``tracks`` as one grid video to ``out``. The frames are composed once; each of
    ``clips`` (``(epoch, domain, frames, fps)``, a view such as the TensorBoard log) gets
    the same frames, so nothing decodes the file to encode it again."""
    frames: Iterator[np.ndarray] | list[np.ndarray] = compose(tracks, cols)
    if clips:
        frames = list(frames)
    count = write_video(iter(frames), out, fps)
    for clip in clips:
        clip(epoch, domain, frames, fps)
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
    gl: str | None = None,
) -> RenderResult:
    """Film the scripted solver of each task of ``keys`` (`salctl.envs.scripted_policy`) for
    ``episodes`` episodes of ``steps`` steps (default the domain's episode length), episode
    ``e`` reset with seed ``seed + e``, and write them to ``out`` as one grid. ``gl``: the
    OpenGL backend (`headless_gl`'s ``backend``)."""
    from salctl.envs.registry import get_domain, parse_task_keys

    out = check_output(out)
    _check_common(episodes, steps, every)
    ordered = _keys(keys)
    if not ordered:
        raise SalctlError("--scripted needs task keys, e.g. --scripted fk/microwave")
    parse_task_keys(",".join(ordered))  # one line naming the valid domains or tasks
    headless_gl(backend=gl)
    from salctl.envs import make_env, scripted_policy
    from salctl.envs.scripted import run_episode

    tracks = []
    for i, key in enumerate(ordered, 1):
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
                    notice(f"[{i}/{len(ordered)}] {key}: scripted episode {e + 1}/{episodes}")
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
    notice: Callable[[str], None] | None = None, by_place: bool = False,
) -> list[Track]:
    """Film evaluation episodes ``0 .. episodes - 1`` of ``epoch`` of ``actor`` (an
    `salctl.networks.Actor` on the CPU, of a run with domain specs ``specs`` and `RunConfig`
    ``cfg``) on each task of ``keys``, acting deterministically, ``steps`` steps each (default
    the run's episode length): one `Track` per task. Only its own environments and the
    evaluation's seeds are used, so filming changes nothing of a run that films (``by_place``:
    those of a run recorded before evaluation seeds were keyed on domain names,
    `salctl.seeds.eval_by_place`)."""
    from salctl.evaluation import EvalSchedule, evaluate_units, open_envs, task_units

    longest = max(s.max_episode_steps for s in specs)
    sched = EvalSchedule(seed=cfg.seed, epoch=epoch, episodes=episodes,
                         max_episode_steps=steps or longest,
                         goals=cfg.train.eval_goals, deterministic=True, stop_at_success=False,
                         keep_states=0, by_place=by_place)
    units = {specs[u.domain_index].task_keys[u.task_index]: u
             for u in task_units(specs, episodes)}
    tracks = []
    for i, key in enumerate(keys, 1):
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
                notice(f"[{i}/{len(keys)}] {key}: epoch {epoch}, {episodes} episode(s) of {length} steps")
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


def film_epoch(actor, specs: Sequence, cfg, epoch: int, run_dir: Path,
               clips: Sequence[Callable] = (), by_place: bool = False) -> list[tuple[Path, dict]]:
    """The clips of a training run's ``epoch`` (``train.video_every``): for each domain, one
    episode of ``train.video_steps`` steps of each of its tasks, every second step a frame, in
    one grid written to `video_path`. Returns each clip's path and meta (domain, tasks, frames,
    successes, returns, seconds per frame); each of ``clips`` gets each clip's frames."""
    out = []
    for s in specs:
        tracks = film_actor(actor, specs, cfg, epoch, list(s.task_keys), episodes=1,
                            steps=cfg.train.video_steps, every=2, size=VIDEO_SIZE,
                            by_place=by_place)
        res = _finish(tracks, video_path(run_dir, epoch, s.name), DEFAULT_FPS, None, epoch,
                      clips, s.name)
        out.append((Path(res.out), {"domain": s.name, "tasks": list(res.tasks),
                                    "frames": res.frames, "successes": res.successes,
                                    "returns": {k: v[0] for k, v in res.returns.items()},
                                    "seconds_per_frame": res.seconds_per_frame[s.name]}))
    return out


# ---- a run ------------------------------------------------------------------------------------


def _policy(run_id: str, run_dir: Path, epoch: str | int, status: str | None, plan,
            notice: Callable[[str], None] | None) -> tuple[object, int]:
    """The actor of the checkpoint of ``epoch`` in ``run_dir`` and that epoch. ``latest`` is
    the newest usable checkpoint by the checkpoint manager's one fallback policy (a damaged
    newest one is passed over for the one before it, said through ``notice``); an epoch
    asked by number is that checkpoint or one line. A run of ``status`` completed without
    checkpoints there has them elsewhere (resuming would not bring them back), a run of any
    other status can be resumed to write them."""
    from salctl.checkpoints import CheckpointManager, Damaged
    from salctl.networks import actor_from_state
    from salctl.status import RunStatus

    manager = CheckpointManager(run_dir)
    have = manager.epochs()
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

    def use(path: Path, state: dict):
        return actor_from_state(plan, state, f"checkpoint {path.name} of run {run_id}")

    if str(epoch).strip().lower() == "latest":
        found = manager.newest(use, notice=notice)
        if found is None:
            raise SalctlError(f"run {run_id} has no readable checkpoint: its checkpoints of "
                              f"epoch(s) {listed} are damaged")
        path, actor = found
        return actor, int(path.stem.rsplit("-", 1)[1])
    try:
        n = int(str(epoch))
    except ValueError:
        raise SalctlError(f"--epoch {epoch!r} must be an epoch number or latest") from None
    if n not in have:
        raise SalctlError(
            f"run {run_id} has no checkpoint of epoch {n}; its checkpoints are of epoch(s) "
            f"{listed} (only the newest two are kept): pass --epoch {max(have)} or latest"
        )
    try:
        state = manager.read(n)
    except Damaged as e:
        raise SalctlError(f"checkpoint {have[n].name} of run {run_id} is damaged ({e}); "
                          f"its checkpoints are of epoch(s) {listed}: pass another --epoch") from None
    return use(have[n], state), n


def _open_db(db_url: str):
    from salctl.db import ResultsDB
    from salctl.db.paths import database_exists

    if not database_exists(db_url):
        raise SalctlError(f"no results database {db_url}; pass --db with the run's database")
    return ResultsDB(db_url, read_only=True)


def render_run(
    db_url: str, run_id: str, out: Path, *, epoch: str | int = "latest",
    tasks: str | Sequence[str] | None = None, episodes: int = 1, steps: int | None = None,
    every: int = 1, size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS,
    cols: int | None = None, notice: Callable[[str], None] | None = None,
    gl: str | None = None,
) -> RenderResult:
    """Film evaluation episodes ``0 .. episodes - 1`` of ``epoch`` of run ``run_id`` for each of
    ``tasks`` (default all the run's tasks) and write them to ``out`` as one grid (the module
    docstring says what is acted and how). ``gl``: the OpenGL backend (`headless_gl`'s
    ``backend``)."""
    from salctl.config import RunConfig
    from salctl.envs.registry import parse_task_keys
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
    actor, n = _policy(run_id, Path(row["run_dir"]), epoch, row["status"], plan, notice)
    headless_gl(backend=gl)

    specs = list(plan.domains)
    cfg = plan.config
    tracks = film_actor(actor, specs, cfg, n, keys, episodes=episodes, steps=steps, every=every,
                        size=size, notice=notice, by_place=eval_by_place(row["versions"]))
    return _finish(tracks, out, fps, cols, n)
