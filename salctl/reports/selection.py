"""Which runs a report is made of, and which procedure (table column) each run belongs to.

A *procedure* is a configuration. Runs are one procedure, its seeds, when their stored
configurations (the run's config JSON, `salctl.config.RunConfig.to_dict`) are equal in every
field but ``seed``, nested sections included: the whole stored dict is compared, whatever
fields the config dataclasses had when the run was stored, so runs that differ in anything else
(epochs, a learning rate, ``train.ratio_ramp``, ...) never share a column. The one exception:
runs whose configurations differ only in a task set that does not overlap (the single-domain
baseline, trained once per domain, paper Table 1) share a column, each task's value coming from
the runs that trained it. Runs whose task sets overlap but differ are different columns. A
column's configuration hash (`salctl.config.config_dict_hash`) is that of its shared
configuration, the config without ``seed`` and ``tasks``.

A column's label is the paper's name from its arch, alignment and ratio (`procedure_label`:
"Single domain", "FK&MW(50/50)", "High FK", "High MW", in every table) when its
configuration matches its preset (``PRESETS[config["preset"]]`` in
`salctl.presets`, as that preset is now), otherwise that name followed by each field that
differs from the preset, written ``section.field=value``, comma-separated and sorted by the
dotted name: ``High FK, train.ratio_ramp=0.5`` or ``FK&MW(50/50), sac.batch_size=32,
train.eval_episodes=3``. Values are written as JSON (``[256,256]``, ``true``), strings bare.
arch, alignment and ratio (already in the name), seed, tasks and preset are never listed, and a
field that the run's config or the preset does not have (a run stored before the field existed)
is not compared. Columns that would still share a label get, in turn, ``preset=NAME`` (when
their presets differ), the other fields whose values differ among them, ``tasks=`` their task
names joined by ``+``, and last ``#1``, ``#2``, ..., until every label is unique.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from salctl.config import config_dict_hash, results_config
from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.reports.names import METHOD, alignment_short, procedure_label
from salctl.status import stopped_held

__all__ = [
    "Column",
    "RunInfo",
    "Selection",
    "alignment_short",
    "procedure_config",
    "procedure_label",
    "select",
]

_PER_RUN = ("seed", "tasks")
"""Config fields that are not part of a procedure: runs of one column differ in them."""
_NAMED = frozenset({"arch", "alignment", "ratio", "seed", "tasks", "preset"})
"""Fields never listed in a label as a difference from the preset."""


@dataclass(frozen=True)
class RunInfo:
    """One run that finished at least one epoch."""

    run_id: str
    seed: int
    status: str
    tasks: tuple[str, ...]
    held: bool = False
    """Completed before its last epoch, once every task had held its threshold
    (``train.stop_after_held``): its curve ends early."""


@dataclass
class Column:
    """One procedure as a table column: its configuration and its runs (seeds)."""

    label: str
    arch: str
    alignment: str
    ratio: str
    preset: str
    runs: list[RunInfo] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    """The configuration its runs share: the stored config without seed and tasks."""

    @property
    def config_hash(self) -> str:
        return config_dict_hash(self.config)

    @property
    def tasks(self) -> list[str]:
        seen: dict[str, None] = {}
        for r in self.runs:
            seen.update(dict.fromkeys(r.tasks))
        return list(seen)

    def runs_with(self, task: str) -> list[RunInfo]:
        return [r for r in self.runs if task in r.tasks]


def procedure_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """What the runs of one procedure share: a run's config without seed, tasks and observer
    fields (`salctl.config.results_config`: a filmed run and an unfilmed one are one
    procedure)."""
    return results_config({k: v for k, v in config.items() if k not in _PER_RUN})


def _flat(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"train": {"epochs": 5}}`` -> ``{"train.epochs": 5}``, at any depth."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _text(value: Any) -> str:
    """A config value as a label writes it: strings bare, anything else compact JSON."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def _preset_changes(config: Mapping[str, Any]) -> list[str]:
    """``section.field=value`` for each field that differs from the config's preset, sorted;
    nothing for a preset that `salctl.presets.PRESETS` does not know."""
    from salctl.presets import PRESETS

    preset = PRESETS.get(str(config.get("preset")))
    if preset is None:
        return []
    base = _flat(json.loads(preset.to_json()))  # JSON-shaped, like the stored config
    ours = _flat(config)
    return [
        f"{k}={_text(ours[k])}"
        for k in sorted(ours.keys() & base.keys())
        if k not in _NAMED and _text(ours[k]) != _text(base[k])
    ]


def _disambiguate(same: list[Column]) -> None:
    """Add to the labels of columns that share one what tells them apart (module docstring)."""
    presets = [f", preset={c.preset}" for c in same]
    if len(set(presets)) > 1:
        for c, extra in zip(same, presets, strict=True):
            c.label += extra
        return
    flats = [_flat(c.config) for c in same]
    keys = sorted({k for f in flats for k in f} - {"preset"})
    differ = [k for k in keys if len({_text(f[k]) if k in f else None for f in flats}) > 1]
    if differ:
        for c, f in zip(same, flats, strict=True):
            c.label += "".join(f", {k}={_text(f[k])}" for k in differ if k in f)
        return
    tasks = [", tasks=" + "+".join(t.split("/", 1)[-1] for t in c.tasks) for c in same]
    if len(set(tasks)) == len(tasks):
        for c, extra in zip(same, tasks, strict=True):
            c.label += extra
        return
    for i, c in enumerate(same, 1):
        c.label += f", #{i}"


def _unique_labels(cols: list[Column]) -> None:
    for _ in range(len(cols) + 4):  # each pass tells some colliding columns apart
        by_label: dict[str, list[Column]] = {}
        for c in cols:
            by_label.setdefault(c.label, []).append(c)
        colliding = [same for same in by_label.values() if len(same) > 1]
        if not colliding:
            return
        for same in colliding:
            _disambiguate(same)
    # Not reached: each pass lengthens only colliding labels, and ``#n`` makes a group unique.
    raise AssertionError("column labels did not become unique")


def _columns(details: Iterable[Mapping[str, Any]]) -> list[Column]:
    """Group runs (`salctl.db.ResultsDB.get_run` dicts) into procedures, merge the disjoint
    task sets of one configuration, and give every column a unique label."""
    configs: dict[str, dict[str, Any]] = {}
    by_tasks: dict[tuple[str, frozenset[str]], list[RunInfo]] = {}
    for d in details:
        shared = procedure_config(d["config"])
        key = config_dict_hash(shared)
        configs.setdefault(key, shared)
        info = RunInfo(d["run_id"], int(d["seed"]), d["status"], tuple(d["tasks"]),
                       stopped_held(d["status"], d["epochs_done"], d["epochs_planned"]))
        by_tasks.setdefault((key, frozenset(info.tasks)), []).append(info)
    slots: dict[str, list[list[RunInfo]]] = {}
    for (key, tasks), infos in by_tasks.items():
        # Same config, disjoint tasks (one single-domain baseline per domain): one column.
        same = slots.setdefault(key, [])
        for slot in same:
            if not tasks & {t for i in slot for t in i.tasks}:
                slot.extend(infos)
                break
        else:
            same.append(list(infos))
    show = len({c["alignment"] for c in configs.values() if c["arch"] == METHOD}) > 1
    cols = []
    for key, same in slots.items():
        cfg = configs[key]
        trained = {t.split("/", 1)[0] for slot in same for i in slot for t in i.tasks}
        domains = [d for d in DOMAINS if d in trained]
        name = procedure_label(cfg["arch"], _alignment_name(cfg), cfg["ratio"], domains,
                               show_alignment=show)
        label = ", ".join([name, *_preset_changes(cfg)])
        for slot in same:
            runs = sorted(slot, key=lambda i: (i.seed, i.run_id))
            cols.append(Column(label, cfg["arch"], cfg["alignment"], cfg["ratio"],
                               str(cfg["preset"]), runs, cfg))  # fmt: skip
    _unique_labels(cols)
    return cols


@dataclass
class Selection:
    """The runs a report is made of: their columns and one row per (run, epoch, task)."""

    db: str
    columns: list[Column]
    frame: Any  # pandas.DataFrame from ResultsDB.task_epochs_frame
    tasks: list[str]
    """Every task key of the selected runs, in run (registry) order, Meta-World first."""

    def domain_tasks(self, domain: str) -> list[str]:
        return [t for t in self.tasks if t.split("/", 1)[0] == domain]

    def held_warning(self, threshold: float) -> str | None:
        """What a report at ``threshold`` above 90% must say of the runs that stopped once
        every task had held 90% (``train.stop_after_held``): they stopped before they could
        reach it, so a cell of theirs that never did is not a failure (None: nothing to say)."""
        from salctl.config import PAPER_THRESHOLD

        held = sum(r.held for c in self.columns for r in c.runs)
        if threshold <= PAPER_THRESHOLD or not held:
            return None
        return (f"warning: {held} run(s) stopped once every task had held "
                f"{PAPER_THRESHOLD * 100:g}% (train.stop_after_held), before they could reach "
                f"{threshold * 100:g}%: in the tables a seed of theirs that had not reached it "
                "counts as never reaching it, and in the findings their last epoch ends the "
                "window of the steps to it")


def _split(value: str | None) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    return items or None


def _alignment_name(cfg: Mapping[str, Any]) -> str:
    """The column's alignment as labels name it: ``auto: METHOD`` for an inferred one."""
    if cfg["alignment"] == "auto":
        return f"auto: {cfg.get('train', {}).get('infer_method', 'transfer')}"
    return cfg["alignment"]


def select(
    db: str,
    *,
    runs: str | Iterable[str] | None = None,
    arch: str | None = None,
    alignment: str | None = None,
    ratio: str | None = None,
) -> Selection:
    """Open ``db`` and pick the runs to report (filters: comma-separated values or lists).

    Raises `SalctlError` for a missing or empty database, an unknown run id, a filter that
    matches no run, or runs that have no finished epoch yet.
    """
    from salctl.db import ResultsDB

    run_ids = _split(runs) if isinstance(runs, str) else (list(runs) if runs is not None else None)
    filters = {"arch": _split(arch), "alignment": _split(alignment), "ratio": _split(ratio)}
    # A read-only open refuses a missing file ("no results database at ...", as every command
    # that reads says) and creates nothing.
    with ResultsDB(db, read_only=True) as store:
        every = store.list_runs()
        if not every:
            raise SalctlError(f"no runs in {db}; train some with salctl train")
        known = {r["run_id"] for r in every}
        for rid in run_ids or ():
            if rid not in known:
                raise SalctlError(f"no run {rid!r} in {db}; `salctl runs list` lists the runs")
        chosen = store.list_runs(run_ids=run_ids, **filters)
        asked = ", ".join(
            f"--{k} {','.join(v)}" for k, v in {"runs": run_ids, **filters}.items() if v
        )
        if not chosen:
            raise SalctlError(f"no runs in {db} match {asked}")
        done = [r for r in chosen if r["epochs_done"] > 0]
        if not done:
            raise SalctlError(
                f"the {len(chosen)} matching run(s) in {db} have no finished epoch yet"
            )
        details = [store.get_run(r["run_id"]) for r in done]
        frame = store.task_epochs_frame([r["run_id"] for r in done])
    tasks: dict[str, None] = {}
    for d in details:
        tasks.update(dict.fromkeys(d["tasks"]))
    rank = {d: i for i, d in enumerate(DOMAINS)}
    ordered = sorted(tasks, key=lambda t: rank.get(t.split("/", 1)[0], len(rank)))
    return Selection(db=db, columns=_columns(details), frame=frame, tasks=ordered)


def subset(sel: Selection, keep: Callable[[Column], bool],
           tasks: Iterable[str] | None = None) -> Selection:
    """The columns of ``sel`` that ``keep`` takes, with their runs' rows, as a selection of
    their own (one figure of a study's procedures, say); with ``tasks``, only the runs that
    trained one of them, and only their rows."""
    import dataclasses

    wanted = None if tasks is None else set(tasks)
    cols = []
    for c in sel.columns:
        if not keep(c):
            continue
        runs = [r for r in c.runs if wanted is None or wanted & set(r.tasks)]
        if runs:
            cols.append(dataclasses.replace(c, runs=runs))
    ids = {r.run_id for c in cols for r in c.runs}
    frame = sel.frame[sel.frame["run_id"].isin(ids)]
    if wanted is not None:
        frame = frame[frame["task"].isin(wanted)]
    names = [t for t in sel.tasks if any(t in c.tasks for c in cols)
             and (wanted is None or t in wanted)]
    return Selection(db=sel.db, columns=cols, frame=frame, tasks=names)
