"""A run planned once: a `RunConfig` checked at the boundary and turned into a frozen `RunPlan`.

Every entry point plans a run here and hands the plan inward: `salctl.launch.create_run` (and
so `salctl train` and each run of a sweep) before it writes a run row, `salctl.launch.
execute_run` from the stored configuration and alignment IDs, and the training loop, which
checks nothing itself. A plan holds the configuration with its defaults filled in, the run's
tasks by domain in registry order, each task's one-hot slot (the alignment restricted to the
run's tasks), the ratio, and the device asked for.

Planning imports neither torch nor gymnasium: architecture, vector-mode, actor-update and
evaluation names are checked against the light tables here, in `salctl.archs` and in the
registry. Whether a CUDA device exists is a question for torch: `check_device` asks it only
when a CUDA device is named, and `RunPlan.torch_device` resolves ``auto`` when training starts
(or a dry run plans). Neither imports torch to hear no from a torch built without GPU support
(`cuda_available`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from salctl.archs import ACTOR_UPDATES, ARCHS, COMPILE_SETTINGS
from salctl.config import MAX_SEED, RunConfig
from salctl.envs.registry import DOMAINS, VECTOR_MODES, split_key
from salctl.errors import SalctlError
from salctl.names import AFFINITY_SPACES, COLLECTORS, EVAL_GOALS, EVALUATORS, INFER_METHODS
from salctl.ratio import check_ratio
from salctl.specs import DomainSpec

__all__ = [
    "DEVICES", "EVAL_GOALS", "DomainSpec", "RunPlan", "check_device", "check_memory",
    "cuda_available", "machine_memory", "plan_run", "transition_bytes",
]

DEVICES = ("auto", "cpu", "cuda")
"""Device names (``cuda:N`` too)."""


@dataclass(frozen=True)
class RunPlan:
    """A checked run, immutable; see the module docstring."""

    config: RunConfig
    """The configuration, ``alignment`` filled in (`RunConfig.with_defaults`)."""
    alignment_ids: Mapping[str, int]
    """Alignment ID of each run task (as recorded on the run row)."""
    domains: tuple[DomainSpec, ...]
    """The run's domains in registry order, each with its tasks and one-hot slots."""
    num_ids: int
    """Width of the task one-hot: distinct IDs among the run's tasks."""
    device: str
    """The device asked for: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``."""

    @property
    def task_keys(self) -> tuple[str, ...]:
        """Every run task, domain by domain (the learner's global task order)."""
        return tuple(k for d in self.domains for k in d.task_keys)

    def replay_bytes(self) -> int:
        """Bytes of the run's replay buffers when full (``buffer_capacity`` per task)."""
        cap = self.config.train.buffer_capacity
        return sum(d.n_tasks * cap * transition_bytes(d.obs_dim, d.action_dim)
                   for d in self.domains)

    def torch_device(self) -> str:
        """The device to train on: ``auto`` becomes ``cuda`` when a GPU is visible, else
        ``cpu``. Imports torch, unless it is built without GPU support (`cuda_available`)."""
        if self.device == "auto":
            return "cuda" if cuda_available() else "cpu"
        check_device(self.device)
        return self.device


def _torch_build_has_gpu() -> bool:
    """False where the installed torch's ``torch/version.py`` says it is built for neither
    CUDA nor ROCm (``cuda`` and ``hip`` both None), read without importing torch (seconds of
    CPU); True where it is built for one or the file does not say (torch is asked then)."""
    import ast
    import importlib.util
    from pathlib import Path

    try:
        spec = importlib.util.find_spec("torch")
        where = spec.submodule_search_locations if spec is not None else None
        if not where:
            return True
        tree = ast.parse((Path(next(iter(where))) / "version.py").read_text())
    except (ImportError, ValueError, OSError, SyntaxError, StopIteration):
        return True
    built = {}
    for node in tree.body:
        target = (node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1
                  else node.target if isinstance(node, ast.AnnAssign) else None)
        if isinstance(target, ast.Name) and target.id in ("cuda", "hip"):
            built[target.id] = node.value
    return not (set(built) == {"cuda", "hip"} and all(
        isinstance(v, ast.Constant) and v.value is None for v in built.values()))


def cuda_available() -> bool:
    """``torch.cuda.is_available()``, without importing torch where it is not loaded yet and
    is built without GPU support (it sees no GPU then, whatever the machine has)."""
    import sys

    if "torch" not in sys.modules and not _torch_build_has_gpu():
        return False
    import torch

    return torch.cuda.is_available()


def transition_bytes(obs_dim: int, action_dim: int) -> int:
    """Bytes of one stored transition: `salctl.buffers.ReplayBuffer` keeps float32 obs,
    next_obs, action, reward and terminated (Meta-World 336, the kitchen 540)."""
    return 4 * (2 * obs_dim + action_dim + 2)


def machine_memory() -> int:
    """Physical memory of this machine in bytes (0 where the OS does not say)."""
    import os

    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 0


def check_memory(plan: RunPlan, allow_oversize: bool = False) -> None:
    """Refuse a run whose full replay buffers would not fit in this machine's memory, unless
    ``allow_oversize`` (the buffers fill as the run goes, so a run may still be started to be
    cut short, or moved to a bigger machine by a sweep)."""
    need, have = plan.replay_bytes(), machine_memory()
    if have and need > have and not allow_oversize:
        raise SalctlError(
            f"the run's replay buffers need {need / 2**30:.1f} GiB when full and this machine "
            f"has {have / 2**30:.1f} GiB; lower train.buffer_capacity or pass --allow-oversize"
        )


def check_device(device: str) -> None:
    """Refuse an unknown device name, or a CUDA device where none is visible (torch is
    imported only then, and only where it is built for a GPU: `cuda_available`)."""
    if device not in DEVICES and not device.startswith("cuda:"):
        raise SalctlError(f"unknown device {device!r}; valid: {', '.join(DEVICES)}")
    if device.startswith("cuda") and not cuda_available():
        raise SalctlError(f"device {device!r} asked for, but no CUDA GPU is visible")


def episode_length(train, domain: str) -> int:
    """The episode length of ``domain``'s tasks under ``train`` (a `TrainConfig`): its
    ``episode_steps`` entry, else ``max_episode_steps`` when positive, else the domain's own."""
    if domain in train.episode_steps:
        return int(train.episode_steps[domain])
    return int(train.max_episode_steps) or DOMAINS[domain].max_episode_steps


def _check_settings(cfg: RunConfig) -> None:
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or not 0 <= cfg.seed <= MAX_SEED:
        raise SalctlError(f"seed must be an integer from 0 to {MAX_SEED} (2**32 - 1), got {cfg.seed!r}")
    t = cfg.train
    for name in (
        "epochs", "steps_per_epoch", "updates_per_step", "eval_episodes",
        "buffer_capacity", "latent_states",
    ):
        if getattr(t, name) < 1:
            raise SalctlError(f"train.{name} must be at least 1")
    if t.max_episode_steps < 0:
        raise SalctlError("train.max_episode_steps must be at least 1, or 0 for each domain's own")
    for name, steps in t.episode_steps.items():
        if name not in DOMAINS:
            raise SalctlError(f"train.episode_steps: unknown domain {name!r}; valid domains: "
                              f"{', '.join(DOMAINS)}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise SalctlError(f"train.episode_steps.{name} must be an integer of at least 1, "
                              f"got {steps!r}")
    if t.warmup_steps < 0 or t.ratio_ramp < 0 or t.ratio_ramp_steps < 0:
        raise SalctlError(
            "train.warmup_steps, train.ratio_ramp and train.ratio_ramp_steps must not be negative"
        )
    if t.eval_goals not in EVAL_GOALS:
        raise SalctlError(
            f"unknown train.eval_goals {t.eval_goals!r}; valid: {', '.join(EVAL_GOALS)}"
        )
    if t.collector not in COLLECTORS:
        raise SalctlError(
            f"unknown train.collector {t.collector!r}; valid: {', '.join(COLLECTORS)}"
        )
    if t.workers < 0:
        raise SalctlError("train.workers must not be negative (0: one per core)")
    if t.evaluator not in EVALUATORS:
        raise SalctlError(
            f"unknown train.evaluator {t.evaluator!r}; valid: {', '.join(EVALUATORS)}"
        )
    if t.affinity_space not in AFFINITY_SPACES:
        raise SalctlError(f"unknown train.affinity_space {t.affinity_space!r}; valid: "
                          f"{', '.join(AFFINITY_SPACES)}")
    if t.affinity_every < 0 or not t.affinity_lr > 0:
        raise SalctlError("train.affinity_every must not be negative and train.affinity_lr "
                          "must be positive")
    if t.eval_workers < 0:
        raise SalctlError("train.eval_workers must not be negative (0: one per core)")
    if t.video_every < 0 or t.video_steps < 1:
        raise SalctlError("train.video_every must not be negative (0: no videos) and "
                          "train.video_steps must be at least 1")
    if t.vector not in VECTOR_MODES:
        raise SalctlError(f"unknown train.vector {t.vector!r}; valid: {', '.join(VECTOR_MODES)}")
    if cfg.sac.batch_size < 1:
        raise SalctlError("sac.batch_size must be at least 1")
    if cfg.sac.actor_update not in ACTOR_UPDATES:
        raise SalctlError(
            f"unknown sac.actor_update {cfg.sac.actor_update!r}; valid: {', '.join(ACTOR_UPDATES)}"
        )
    if cfg.sac.compile not in COMPILE_SETTINGS:
        raise SalctlError(
            f"unknown sac.compile {cfg.sac.compile!r}; valid: {', '.join(COMPILE_SETTINGS)}"
        )


def _check_auto(cfg: RunConfig, by_domain: dict[str, list[str]]) -> None:
    """``--alignment auto`` needs tasks of two domains or more, an architecture that shares IDs
    across domains, and a known method."""

    t = cfg.train
    if ARCHS[cfg.arch].single_domain:
        raise SalctlError(f"--alignment auto infers shared IDs, which arch {cfg.arch!r} never has")
    if len(by_domain) < 2:
        raise SalctlError("--alignment auto needs tasks of at least two domains")
    if t.infer_method not in INFER_METHODS:
        raise SalctlError(
            f"unknown train.infer_method {t.infer_method!r}; valid: {', '.join(INFER_METHODS)}"
        )
    if t.infer_epochs < 1:
        raise SalctlError("train.infer_epochs must be at least 1")


def plan_run(
    cfg: RunConfig, device: str = "auto", alignment_ids: Mapping[str, int] | None = None
) -> RunPlan:
    """Check ``cfg`` and plan it; nothing is created. ``alignment_ids`` (task -> ID) default
    to the configuration's alignment file; a stored run passes the IDs recorded for it, so a
    worker trains exactly what was planned even where the file differs."""
    cfg = cfg.with_defaults()
    if cfg.arch not in ARCHS:
        raise SalctlError(f"unknown arch {cfg.arch!r}; valid: {', '.join(ARCHS)}")
    if not cfg.tasks:
        raise SalctlError("a run needs at least one task")
    by_domain: dict[str, list[str]] = {}
    for key in cfg.tasks:
        domain, _ = split_key(key)
        by_domain.setdefault(domain, []).append(key)
    if len(set(cfg.tasks)) != len(cfg.tasks):
        raise SalctlError("a run lists a task twice")
    check_ratio(cfg.ratio, list(by_domain))
    spec = ARCHS[cfg.arch]
    if spec.single_domain and len(by_domain) != 1:
        raise SalctlError(
            f"arch {cfg.arch!r} trains one domain; --tasks spans {', '.join(by_domain)}"
        )
    _check_settings(cfg)
    if device not in DEVICES and not device.startswith("cuda:"):
        raise SalctlError(f"unknown device {device!r}; valid: {', '.join(DEVICES)}")
    if cfg.alignment == "auto":
        _check_auto(cfg, by_domain)
    if alignment_ids is None:
        from salctl.alignments import AUTO, load_alignment

        alignment = load_alignment("unique" if cfg.alignment == AUTO else cfg.alignment)
        missing = [k for k in cfg.tasks if k not in alignment.ids]
        if missing:
            raise SalctlError(f"alignment {alignment.name} has no ID for {missing[0]}")
        alignment_ids = {k: alignment.ids[k] for k in cfg.tasks}
    else:
        missing = [k for k in cfg.tasks if k not in alignment_ids]
        if missing:
            raise SalctlError(f"the run's recorded alignment has no ID for {missing[0]}")
        alignment_ids = {k: int(alignment_ids[k]) for k in cfg.tasks}
    distinct = sorted(set(alignment_ids.values()))
    slot = {v: i for i, v in enumerate(distinct)}
    if spec.single_domain and len(distinct) != len(cfg.tasks):
        shared = [k for k in cfg.tasks
                  if list(alignment_ids.values()).count(alignment_ids[k]) > 1]
        raise SalctlError(
            f"arch {cfg.arch!r} gives every task its own one-hot slot (paper appendix D), "
            f"but alignment {cfg.alignment} gives {', '.join(shared)} one slot; "
            "use --alignment unique"
        )
    domains = tuple(
        DomainSpec(
            name=d,
            obs_dim=DOMAINS[d].obs_dim,
            action_dim=DOMAINS[d].action_dim,
            goal_dim=DOMAINS[d].goal_dim,
            task_keys=tuple(keys),
            task_ids=tuple(slot[alignment_ids[k]] for k in keys),
            reward_version=cfg.reward_versions.get(d),
            max_episode_steps=episode_length(cfg.train, d),
        )
        for d in DOMAINS
        if (keys := [k for k in cfg.tasks if split_key(k)[0] == d])
    )
    return RunPlan(cfg, dict(alignment_ids), domains, len(distinct), device)
