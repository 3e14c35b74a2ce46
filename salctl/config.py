"""Run configuration: frozen, typed dataclasses, stored with each run as JSON plus a hash.

Presets (``mini``, ``cpu``, ``paper``) live in `salctl.presets`; a YAML file may override any field
by name, section by section (``net:``, ``sac:``, ``train:``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

OBSERVER = "observer"
"""Field metadata key of an *observer*: a field that changes what a run shows (videos, a
TensorBoard log) or where it ends (``train.stop_after_held``), and nothing of what any of its
epochs computes. Observers are stored with the run and left out of its hash
(`results_config`), so a run filmed and the same run unfilmed are one configuration, a run
stopped early holds the first epochs of the same run trained to the end, and adding an
observer field leaves every stored hash as it was."""

MAX_SEED = 2**32 - 1
"""The largest seed salctl takes (a run's, t-SNE's, a random alignment's): 0 .. 2**32 - 1 is
what every generator a seed reaches accepts, numpy's `RandomState` (scikit-learn's
``random_state``) the narrowest; a negative seed fails in numpy's `SeedSequence`."""


PAPER_THRESHOLD = 0.9
"""The success rate the paper's Tables 1, 4 and 5 count samples up to; ``train.stop_after_held``
stops at it."""


def _observer(default: Any) -> Any:
    return field(default=default, metadata={OBSERVER: True})


@dataclass(frozen=True, kw_only=True)
class NetConfig:
    """Network widths and depths (the prototype's 400-unit layers; docs/protocol.md, "The paper
    preset")."""

    translation_hidden: tuple[int, ...] = (400, 400)
    """Hidden layers of each domain's translation layer, before the latent layer."""
    latent_dim: int = 400
    """Width of the shared latent space (translation output, trunk width)."""
    trunk_hidden: tuple[int, ...] = (400,) * 6
    """Shared trunk layers (pi_eta in the paper)."""
    pad_hidden: tuple[int, ...] = ()
    """Padded architectures only: shared layers before the trunk's input layer. Empty (the
    paper's Figure 2 baselines, which drop the translation layers) leaves a padded actor two
    layers shallower than ``sal``; ``translation_hidden``'s widths make the depths equal."""
    head_hidden: tuple[int, ...] = (400, 400)
    """Hidden layers of each action head before the per-task output slice."""
    critic_hidden: tuple[int, ...] = (400, 400, 400)
    """Hidden layers of each domain's twin multi-head Q network."""
    log_std_min: float = -20.0
    """Lower clip of the policy's log standard deviation."""
    log_std_max: float = 2.0
    """Upper clip of the policy's log standard deviation."""


@dataclass(frozen=True, kw_only=True)
class SACConfig:
    """Multi-task SAC hyperparameters."""

    actor_lr: float = 3e-4
    """Adam learning rate of the policy."""
    critic_lr: float = 3e-4
    """Adam learning rate of the Q networks."""
    alpha_lr: float = 3e-4
    """Adam learning rate of the per-task log temperatures."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target Q networks."""
    init_alpha: float = 1.0
    """Initial temperature of every task."""
    target_entropy_scale: float = 1.0
    """Target entropy of a task is ``-target_entropy_scale * action_dim`` of its domain."""
    grad_clip: float = 1.0
    """Max global gradient norm of each network optimizer step (0 disables); the temperatures
    are not clipped (the prototype's choice)."""
    batch_size: int = 640
    """Transitions per domain per gradient step, split equally over that domain's tasks (the
    prototype's 640 per domain). A ratio schedule splits the total, ``batch_size`` x the number
    of domains, between the domains; a single-domain run and a two-domain 50-50 run of the same
    tasks so consume the same samples of each task per gradient step."""
    actor_update: str = "per-domain"
    """``per-domain``: each gradient step updates the domains one after another in registry
    order, each on its own batch, with its own Adam optimizer over its translation layer, its
    action head and the shared trunk (paper section 3.3); ``joint``: one step of one optimizer
    on the union of all domains' samples. See docs/protocol.md for how a ratio acts in each."""
    compile: str = "auto"
    """Run the learner's hot paths through ``torch.compile``: the acting forward pass and the
    losses with their forward and backward passes of each update (critic, actor, temperature;
    `salctl.sac`). ``auto`` (the default) compiles on a CUDA device and not on the CPU; ``on``
    and ``off`` force it. Results match the eager learner's to float tolerance (the same noise,
    drawn from the learner's own generators outside the compiled code; the same state for a
    resume), not bit for bit: compiled kernels may sum in another order. In YAML, quote the
    value (``compile: "on"``): a bare on or off reads as a boolean."""


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """The training loop's schedule."""

    epochs: int = 10
    """Epochs; each epoch is training steps followed by an evaluation."""
    steps_per_epoch: int = 1000
    """Env steps per task per epoch."""
    warmup_steps: int = 1000
    """Env steps per task with uniform random actions and no updates."""
    updates_per_step: int = 1
    """Gradient steps per vector env step (one step of every task)."""
    buffer_capacity: int = 1_000_000
    """Replay capacity per task."""
    eval_episodes: int = 10
    """Evaluation episodes per task at the end of each epoch (paper appendix D: 100)."""
    eval_goals: str = "cycle"
    """Which goal each Meta-World evaluation episode has: ``cycle``: episode k of an evaluation
    takes the task's goal k mod 50, so 100 episodes cover each of the 50 goals twice, in a
    fixed order; ``random``: the environment's seeded draw. Kitchen goals are fixed; its
    episodes differ by their seeded resets."""
    eval_deterministic: bool = True
    """Evaluate the deterministic action tanh(mean) rather than a policy sample."""
    eval_stop_at_success: bool = True
    """End an evaluation episode at its first success (Meta-World's protocol); its return is
    summed up to there."""
    max_episode_steps: int = 0
    """Episode length (truncation) of every domain's tasks; 0: each domain's own
    (`salctl.envs.Domain.max_episode_steps`: Meta-World and the kitchen 500, Fetch 50).
    ``episode_steps`` overrides it domain by domain."""
    episode_steps: dict[str, int] = field(default_factory=dict)
    """Domain -> its episode length in this run, over ``max_episode_steps`` and the domain's own
    (``{fk: 280}``)."""
    ratio_ramp_steps: int = 2_000_000
    """Gradient steps over which a high-* ratio moves linearly from 90/10 to 50/50: by default
    the paper preset's whole run (2M gradient steps), at every scale, so that a shorter run
    follows the paper's schedule and stays in its early regime (40k steps of a cpu run end near
    89/11; docs/protocol.md, "The data ratio"). 0: the ramp is ``ratio_ramp``, a fraction of
    the run's own length (how runs stored before this field ramped)."""
    ratio_ramp: float = 1.0
    """With ``ratio_ramp_steps`` 0 only: the fraction of the run over which a high-* ratio
    moves linearly to 50/50."""
    vector: str = "sync"
    """How each domain's tasks are stepped together: ``sync`` or ``async`` (subprocesses);
    with ``collector: inline`` only."""
    collector: str = "inline"
    """``inline``: the loop steps the simulators, then takes its gradient steps; ``parallel``:
    every task of every domain steps in ``workers`` processes (shared memory) while the learner
    takes the step's gradient steps on the transitions up to the previous step; ``decoupled``:
    the same, and the workers act too, each with CPU copies of the policy the learner
    publishes for every step (salctl/decoupled.py). All are deterministic for a seed (and,
    for ``decoupled``, a worker count) and resume exactly; they are different runs
    (docs/protocol.md)."""
    workers: int = 0
    """``collector: parallel`` or ``decoupled``: worker processes (0: one per core of this
    machine)."""
    evaluator: str = "inline"
    """``inline``: each epoch's evaluation runs in the training process; ``parallel``: in
    ``eval_workers`` processes on a snapshot of the policy. An evaluation's result depends only
    on the policy and the seed, so both give the same records (salctl/evaluation.py)."""
    eval_workers: int = 0
    """``evaluator: parallel``: worker processes (0: one per core of this machine)."""
    eval_overlap: bool = True
    """``evaluator: parallel``: evaluate epoch e while epoch e+1 trains; epoch e's record is
    written once its evaluation is in, and the checkpoint of epoch e carries the evaluation
    still due, so a resumed run redoes it (docs/protocol.md)."""
    latent_states: int = 64
    """States per task kept from evaluation for the t-SNE latents (first and last epoch)."""
    affinity_every: int = 0
    """Measure the inter-task gradient affinity (TAG, `salctl.affinity`) every this many
    gradient steps and store its sums with each epoch, the whole run's and the epoch's own (0:
    never). It changes nothing of the training; ``salctl alignment infer --method affinity``
    reads it."""
    affinity_space: str = "action"
    """What the affinity's lookahead step moves: ``action`` (each domain's batch actions, within
    each domain) or ``parameters`` (the weights all domains share, TAG as published)."""
    affinity_lr: float = 0.01
    """Step size of the affinity's lookahead gradient step."""
    infer_method: str = "transfer"
    """``--alignment auto``: how the alignment is inferred (`salctl.infer.methods`)."""
    infer_epochs: int = 2
    """``--alignment auto``: epochs of the calibration run with unique IDs."""
    infer_threshold: float = 1.0
    """``--alignment auto``: z-score a cross-domain pair needs to share an ID
    (`salctl.infer.matching`)."""
    stop_after_held: int = _observer(0)
    """End the run once every task has been at 90% success or more (the paper's threshold) in
    this many evaluations in a row (0: never; the run trains its ``epochs``). It stops as
    completed, with the epochs it trained; recorded with the run, and out of its hash, since
    the epochs it keeps are those the run trained to the end would have (an observer). With
    ``eval_overlap`` the epoch training while the deciding evaluation ran is kept too."""
    video_every: int = _observer(0)
    """Film a clip of each domain every this many epochs and at the last (0: never): the
    epoch's policy acting deterministically on every task of the domain, one labelled tile
    per task, written beside the checkpoints as ``video-EEEE-DOMAIN.mp4`` and listed by
    ``salctl runs show`` (`salctl.render.film_policy`). An observer: the run's records are the
    same with or without it."""
    video_steps: int = _observer(100)
    """Env steps of each clip's episode (every second step is a frame). A frame costs about
    0.2 s (Meta-World) to 0.4 s (kitchen) per task on a CPU without a GPU renderer."""
    tensorboard: str = _observer("")
    """Folder of a TensorBoard log (empty: none): each run logs into its own subfolder, named
    by its procedure label, seed and id (`salctl.tensorboard`). ``--tensorboard DIR`` on
    ``train``, ``sweep`` and ``worker`` sets it. An observer."""


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything that defines a run besides the seed-independent software versions."""

    arch: str = "sal"
    """Architecture name (`salctl.networks.ARCHS`)."""
    alignment: str = ""
    """Alignment name or path (`alignments/`); empty: the architecture's default
    (`salctl.archs.default_alignment`: ``unique`` for ``single``, ``manual`` otherwise), filled
    in by `salctl.presets.make_config` and `salctl.launch.create_run`."""
    ratio: str = "50-50"
    """Data ratio schedule (`salctl.ratio.ratios`)."""
    tasks: tuple[str, ...] = ()
    """Task keys of the run, in registry order."""
    seed: int = 0
    """Seed of environments, networks, buffers and exploration, 0 .. `MAX_SEED`."""
    preset: str = "mini"
    """Name of the preset the values started from."""
    reward_versions: dict[str, str] = field(default_factory=lambda: _current_reward_versions())
    """Domain -> the reward version its tasks train and evaluate on
    (`salctl.envs.registry.Domain.reward_versions`; the kitchen's are in docs/domains.md,
    "Reward versions"). A run records the versions of the paper's versioned domains, trained
    or not, and of each versioned domain it trains (`salctl.envs.registry.recorded_domains`),
    so a changed reward makes a new procedure (reports never put runs of different rewards in
    one column) and an installed plugin changes no run of the paper's tasks. A run stored
    before versions existed reads as each domain's first version (`from_dict`)."""
    net: NetConfig = field(default_factory=NetConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        # A versioned plugin domain among the tasks records its current version (the default
        # holds the paper's domains only).
        from salctl.envs.registry import current_reward_versions, recorded_domains

        extra = {k: v for k, v in current_reward_versions(recorded_domains(self.tasks)).items()
                 if k not in self.reward_versions}
        if extra:
            object.__setattr__(self, "reward_versions", {**self.reward_versions, **extra})

    def with_defaults(self) -> RunConfig:
        """This configuration with an empty ``alignment`` set to the architecture's default."""
        if self.alignment:
            return self
        from salctl.archs import default_alignment

        return dataclasses.replace(self, alignment=default_alignment(self.arch))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def config_hash(self) -> str:
        return config_dict_hash(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        """Inverse of `to_dict` (JSON lists back to tuples)."""

        def fields(values: dict) -> dict:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}

        top = fields({k: v for k, v in data.items() if k not in _SECTIONS})
        if "reward_versions" not in top:
            from salctl.envs.registry import first_reward_versions, recorded_domains

            top["reward_versions"] = first_reward_versions(
                recorded_domains(top.get("tasks", ())))
        sections = {k: fields(data[k]) for k in _SECTIONS}
        for (section, name), value in _BEFORE.items():
            sections[section].setdefault(name, value)
        return cls(**top, **{k: kind(**sections[k]) for k, kind in _SECTIONS.items()})


_SECTIONS = {"net": NetConfig, "sac": SACConfig, "train": TrainConfig}

_BEFORE: dict[tuple[str, str], Any] = {("train", "ratio_ramp_steps"): 0}
"""Fields added after runs were stored whose default is not what those runs did: the value a
stored configuration without the field stands for (`RunConfig.from_dict`). The top-level
``reward_versions`` is read the same way (each domain's first version)."""


def _current_reward_versions() -> dict[str, str]:
    from salctl.envs.registry import current_reward_versions

    return current_reward_versions()


def _observers(kind: type) -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(kind) if f.metadata.get(OBSERVER))


OBSERVERS: dict[str | None, frozenset[str]] = {
    None: _observers(RunConfig), **{k: _observers(v) for k, v in _SECTIONS.items()},
}
"""The observer fields (`OBSERVER`) of the top level (``None``) and of each section."""


def results_config(data: dict) -> dict:
    """A JSON-ready config dict (whole, or without some keys) without its observer fields:
    what decides a run's records."""
    out = {k: v for k, v in data.items() if k not in OBSERVERS[None]}
    for name in _SECTIONS:
        if isinstance(out.get(name), dict):
            out[name] = {k: v for k, v in out[name].items() if k not in OBSERVERS[name]}
    return out


def config_dict_hash(data: dict) -> str:
    """Hash of a JSON-ready config dict without its observer fields (`results_config`):
    sha256 of its sorted-key JSON, 16 hex digits. A run's `RunConfig.config_hash`; reports
    hash a procedure's shared configuration with it."""
    text = json.dumps(results_config(data), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
