"""The domain registry: everything that differs between domains lives here.

A domain is a fixed, ordered list of tasks with one observation and action size. Task keys are
written ``domain/task`` (``mw/reach-v3``, ``fk/microwave``). A domain is one `Domain` record
and one module with a ``make_task_env(task, seed, max_episode_steps)`` function and a
``TASK_TABLE`` dict (each task's ``reward``, ``success`` and ``proof`` texts); nothing in the
learner, the loop or the reports names a domain. The record also carries what reports need: a
label ("Meta-World"), a short name ("MW", as in the paper's "High MW"), a plot marker, a colour
map and the name of its per-domain table.

Third-party domains: a package registers one through the ``salctl.domains`` entry-point group
(its value a `Domain`), or a program calls `register_domain`. The entry points are loaded the
first time `DOMAINS` is read, not when this module is imported: a plugin module imports
`Domain` from here, and if it is imported before salctl it must be whole by the time its entry
point is loaded. docs/domains.md shows a plugin.

This module imports nothing heavy: the environment modules are imported only when an environment
is built or described.
"""

from __future__ import annotations

import importlib
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

from salctl.errors import SalctlError

PLUGIN_GROUP = "salctl.domains"
"""Entry-point group of third-party domains."""
VECTOR_MODES = ("sync", "async")
"""How a domain's tasks step together (`salctl.envs.vector.TaskVectorEnv`)."""


@dataclass(frozen=True)
class Domain:
    """A set of tasks that share one state and action space."""

    name: str
    """Short name used in task keys, e.g. ``mw``."""
    title: str
    """Human name, e.g. ``Meta-World MT10``."""
    tasks: tuple[str, ...]
    """Task names in the domain's fixed order."""
    obs_dim: int
    """Size of the raw observation (including the goal)."""
    action_dim: int
    """Size of the action; every action space is Box(-1, 1)."""
    goal_dim: int
    """The last ``goal_dim`` observation entries are the goal position (for padded layouts)."""
    module: str
    """Module holding ``make_task_env`` and ``TASK_TABLE``; imported lazily."""
    max_episode_steps: int = 500
    """Default episode length (truncation), both domains 500 as in the prototype."""
    label: str = ""
    """Name in report titles, e.g. ``Meta-World`` (default: ``title``)."""
    short: str = ""
    """Abbreviation in column labels, e.g. ``MW`` in "High MW" (default: ``name`` upper-cased)."""
    marker: str = "s"
    """Matplotlib marker of the domain's points in t-SNE plots."""
    colormap: str = "Greys"
    """Matplotlib colour map of the domain's curves when each task is drawn."""
    table: str = ""
    """Name of the domain's own table in ``salctl report tables`` (the paper's ``table4`` and
    ``table5``; default ``table-<name>``)."""
    step_cost: float = 1.0
    """Relative cost of one simulator step (a Meta-World step is 1), used only to deal
    evaluation work evenly over worker processes (`salctl.evaluation.deal_units`)."""
    diagnostics: tuple[str, ...] = ()
    """``info`` keys (0.0 or 1.0 on every step) that evaluation counts beside success: the
    episodes in which each was ever 1 before the episode's evaluation stopped, stored with each
    epoch as the rate ``NAME@TASK_KEY`` among the epoch's statistics. Diagnostics only: success
    stays the record."""
    reward_versions: tuple[str, ...] = ()
    """The domain's reward versions, oldest first; the last is the one new runs train on.
    Empty: one unversioned reward. A versioned domain's ``make_task_env`` takes
    ``reward_version``; every run records the version of each versioned domain
    (`salctl.config.RunConfig.reward_versions`), so a changed reward is a new procedure and the
    runs recorded before it keep theirs."""
    reward_version: str = ""
    """The version new runs train on (default: the last of `reward_versions`); later ones are
    there for studies to name until they have been shown to learn."""

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[a-z][a-z0-9_-]*", self.name or ""):
            raise SalctlError(
                f"domain name {self.name!r} must be lower-case letters, digits, '-' or '_'"
            )
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise SalctlError(f"domain {self.name!r} needs distinct task names")
        if min(self.obs_dim, self.action_dim, self.max_episode_steps) < 1:
            raise SalctlError(f"domain {self.name!r}: sizes and episode length must be positive")
        if not 0 <= self.goal_dim <= self.obs_dim:
            raise SalctlError(f"domain {self.name!r}: goal_dim must lie in [0, obs_dim]")
        if self.reward_versions and not self.reward_version:
            object.__setattr__(self, "reward_version", self.reward_versions[-1])
        if self.reward_version and self.reward_version not in self.reward_versions:
            raise SalctlError(f"domain {self.name!r}: reward_version {self.reward_version!r} "
                              f"is not among its reward_versions")
        for field, value in (("label", self.title), ("short", self.name.upper()),
                             ("table", f"table-{self.name}")):
            if not getattr(self, field):
                object.__setattr__(self, field, value)

    def check_reward_version(self, version: str) -> str:
        """``version`` when this domain has it, else a one-line error naming the valid ones."""
        if str(version) not in self.reward_versions:
            valid = ", ".join(self.reward_versions) or "none (its reward is not versioned)"
            raise SalctlError(
                f"unknown {self.name} reward version {version!r}; valid versions: {valid}"
            )
        return str(version)

    def version_rank(self, version: str) -> int:
        """How late ``version`` comes among this domain's reward versions (0: the first; -1:
        not one of them), the order reports sort versions by."""
        v = str(version)
        return self.reward_versions.index(v) if v in self.reward_versions else -1

    def task_keys(self) -> tuple[str, ...]:
        return tuple(f"{self.name}/{t}" for t in self.tasks)

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)


MW_TASKS = (
    "reach-v3",
    "push-v3",
    "pick-place-v3",
    "door-open-v3",
    "drawer-open-v3",
    "drawer-close-v3",
    "button-press-topdown-v3",
    "peg-insert-side-v3",
    "window-open-v3",
    "window-close-v3",
)

FK_TASKS = (
    "microwave",
    "right-hinge-cabinet",
    "left-hinge-cabinet",
    "light-switch",
    "top-right-burner",
    "top-left-burner",
    "bottom-right-burner",
    "bottom-left-burner",
    "slide-cabinet",
    "kettle",
)

class _Registry(dict):
    """The registry's dict, which loads the plugin entry points (`_load_plugins`) before it is
    first read. Writes do not load them: the built-in domains are written at import."""

    _state = "unloaded"

    def _ready(self) -> None:
        if self._state == "unloaded":
            self._state = "loading"  # reads while the plugins register see what is there
            try:
                _load_plugins()
            finally:
                self._state = "loaded"

    def __getitem__(self, key):
        self._ready()
        return super().__getitem__(key)

    def __contains__(self, key) -> bool:
        self._ready()
        return super().__contains__(key)

    def __iter__(self):
        self._ready()
        return super().__iter__()

    def __reversed__(self):
        self._ready()
        return super().__reversed__()

    def __len__(self) -> int:
        self._ready()
        return super().__len__()

    def __repr__(self) -> str:
        self._ready()
        return super().__repr__()

    def __eq__(self, other) -> bool:
        self._ready()
        return super().__eq__(other)

    __hash__ = None  # type: ignore[assignment]

    def keys(self):
        self._ready()
        return super().keys()

    def values(self):
        self._ready()
        return super().values()

    def items(self):
        self._ready()
        return super().items()

    def get(self, key, default=None):
        self._ready()
        return super().get(key, default)

    def copy(self) -> dict:
        self._ready()
        return dict(super().items())


DOMAINS: dict[str, Domain] = _Registry({
    "mw": Domain(
        name="mw",
        title="Meta-World MT10",
        tasks=MW_TASKS,
        obs_dim=39,
        action_dim=4,
        goal_dim=3,
        module="salctl.envs.mw",
        label="Meta-World",
        short="MW",
        marker="o",
        colormap="Blues",
        table="table4",
    ),
    "fk": Domain(
        name="fk",
        title="Franka Kitchen (ten single-task environments)",
        tasks=FK_TASKS,
        obs_dim=62,
        action_dim=9,
        goal_dim=3,
        module="salctl.envs.fk",
        step_cost=5.0,  # bench/envs.py: a kitchen step costs about five Meta-World ones
        reward_versions=("1", "2", "3", "4", "5", "6", "7"),  # salctl.envs.fk.REWARD_VERSIONS
        reward_version="7",  # salctl.envs.fk.REWARD_VERSION
        diagnostics=("kitchen_completed",),  # salctl.envs.fk.KITCHEN_THRESHOLD
        label="Franka Kitchen",
        short="FK",
        marker="^",
        colormap="Oranges",
        table="table5",
    ),
})
"""Every registered domain, built-in ones first, in registration order (the registry order);
the plugins' are loaded when it is first read."""


def register_domain(domain: Domain) -> Domain:
    """Add ``domain`` to the registry; refused when its name, short name or table is taken."""
    if not isinstance(domain, Domain):
        raise SalctlError(f"register_domain needs a salctl.envs.registry.Domain, got {domain!r}")
    for other in DOMAINS.values():
        for field in ("name", "short", "table"):
            if getattr(other, field) == getattr(domain, field):
                raise SalctlError(
                    f"domain {domain.name!r}: {field} {getattr(domain, field)!r} is already "
                    f"used by domain {other.name!r}"
                )
    DOMAINS[domain.name] = domain
    return domain


def _load_plugins() -> None:
    """Register the domains of the ``salctl.domains`` entry points; a broken one is skipped
    with a one-line warning naming it."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=PLUGIN_GROUP):
        try:
            value = ep.load()
            register_domain(value() if callable(value) and not isinstance(value, Domain)
                            else value)
        except Exception as e:  # a third party's code: any failure is reported, not raised
            warnings.warn(
                f"salctl: domain plugin {ep.name!r} ({ep.value}) not loaded: {e}", stacklevel=2
            )



PAPER_DOMAINS = ("mw", "fk")
"""The paper's two domains, built in: the presets, every study and a run given no tasks train
their twenty tasks, whatever plugin domains are installed."""


def paper_task_keys() -> tuple[str, ...]:
    """The paper's twenty tasks (Meta-World MT10, then the kitchen's ten), in registry order."""
    return tuple(k for d in PAPER_DOMAINS for k in DOMAINS[d].task_keys())


def all_task_keys() -> tuple[str, ...]:
    """Every registered task key, in registry order."""
    return tuple(k for d in DOMAINS.values() for k in d.task_keys())


def recorded_domains(tasks: Sequence[str] = ()) -> tuple[str, ...]:
    """The domains whose reward versions a run on ``tasks`` records: the paper's two, trained
    or not (so every run of the paper's tasks keeps one hash whatever plugins are installed),
    and the domain of each of ``tasks``, in registry order."""
    named = set(PAPER_DOMAINS) | {str(t).split("/", 1)[0] for t in tasks}
    return tuple(d for d in DOMAINS if d in named)


def _versioned(domains: Sequence[str] | None) -> list[Domain]:
    """The installed versioned domains among ``domains`` (None: `recorded_domains` of no
    tasks, the paper's)."""
    names = recorded_domains() if domains is None else domains
    return [DOMAINS[n] for n in names if n in DOMAINS and DOMAINS[n].reward_versions]


def current_reward_versions(domains: Sequence[str] | None = None) -> dict[str, str]:
    """Domain -> the reward version a new run trains on, for each versioned domain among
    ``domains`` (None: the paper's)."""
    return {d.name: d.reward_version for d in _versioned(domains)}


def first_reward_versions(domains: Sequence[str] | None = None) -> dict[str, str]:
    """Domain -> its first reward version, for each versioned domain among ``domains`` (None:
    the paper's): what a run stored before versions existed used."""
    return {d.name: d.reward_versions[0] for d in _versioned(domains)}


def get_domain(name: str) -> Domain:
    """The domain called ``name``, or a one-line error listing the valid names."""
    try:
        return DOMAINS[name]
    except KeyError:
        raise SalctlError(
            f"unknown domain {name!r}; valid domains: {', '.join(DOMAINS)}"
        ) from None


def check_task(domain: str, task: str) -> Domain:
    """Validate ``domain``/``task`` and return the domain."""
    d = get_domain(domain)
    if task not in d.tasks:
        raise SalctlError(
            f"unknown task {task!r} in domain {domain!r}; valid tasks: {', '.join(d.tasks)}"
        )
    return d


def split_key(key: str) -> tuple[str, str]:
    """``'mw/reach-v3'`` -> ``('mw', 'reach-v3')``, validated."""
    domain, sep, task = key.partition("/")
    if not sep:
        raise SalctlError(
            f"task key {key!r} must be written domain/task, e.g. mw/reach-v3 or fk/microwave"
        )
    check_task(domain, task)
    return domain, task


def parse_task_keys(text: str | None) -> tuple[str, ...]:
    """A comma-separated list of task keys, validated and in registry order; None means all."""
    if text is None or not text.strip():
        return all_task_keys()
    keys = [k.strip() for k in text.split(",") if k.strip()]
    for k in keys:
        split_key(k)
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise SalctlError(f"task keys given twice: {', '.join(dup)}")
    wanted = set(keys)
    return tuple(k for k in all_task_keys() if k in wanted)


def describe_tasks() -> list[dict]:
    """One row per task of every domain: what ``salctl envs`` prints."""
    rows = []
    for d in DOMAINS.values():
        table = d.load().TASK_TABLE
        for t in d.tasks:
            rows.append(
                {
                    "key": f"{d.name}/{t}",
                    "domain": d.name,
                    "task": t,
                    "obs_dim": d.obs_dim,
                    "action_dim": d.action_dim,
                    "max_episode_steps": d.max_episode_steps,
                    "reward": table[t]["reward"],
                    "success": table[t]["success"],
                    "proof": table[t].get("proof", ""),
                }
            )
    return rows
