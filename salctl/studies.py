"""The paper's experiments as named, reproducible grids of runs (``salctl study``).

A study is a set of procedures (arch, alignment, ratio, and the domains it trains) with a number
of seeds, the paper's figure or table it rebuilds, and what its report draws. A *scale* gives
every study the same base configuration and task set: ``paper`` the paper preset on all twenty
tasks, ``cpu`` a configuration a 2-core machine finishes, ``mini`` seconds for tests. A study at
a scale is one sweep spec (`salctl.sweep`, several grids): `spec` writes it, and ``salctl sweep``
runs that file as it is, so a study is resumable and idempotent as sweeps are.

Which runs belong to a study at a scale is decided by configuration, not by a tag: a run belongs
to procedure P when its stored configuration, without its seed, is the one P plans
(`procedure_hash`). So ``study status`` and ``study report`` find a study's runs in any
database, whoever created them, and a run is shared by every study that plans it (Figure 7's run
is Table 1's SAL run). docs/protocol.md, "The paper's studies", says where each study's grid
comes from in the paper and which readings are ours.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from salctl.envs.registry import PAPER_DOMAINS  # every study trains the paper's domains
from salctl.errors import SalctlError

__all__ = [
    "SCALES",
    "STUDIES",
    "Procedure",
    "Scale",
    "Study",
    "get_scale",
    "get_study",
    "TimeLeft",
    "plan_procedure",
    "procedure_hash",
    "spec",
    "time_left",
]



@dataclass(frozen=True)
class Procedure:
    """One line of a figure or one column of a table."""

    key: str
    """Short name, unique in its study (``single-mw``, ``high-fk``)."""
    label: str
    """The paper's name for it (``Single domain``, ``High FK``, ``SAL``)."""
    arch: str
    alignment: str
    ratio: str = "50-50"
    domains: tuple[str, ...] = PAPER_DOMAINS
    """Domains whose tasks it trains (the single-domain baseline: one)."""
    paper_column: str | None = None
    """Its column in the paper's Tables 4 and 5 (`salctl/data/paper_tables.yaml`)."""
    tasks: tuple[str, ...] | None = None
    """Its own task set at every scale (None: the scale's tasks of ``domains``)."""
    config: dict[str, Any] | None = None
    """Fields it sets over the study's configuration, as a config file writes them
    (``{"reward_versions": {"fk": "1"}}``)."""


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    """Where the paper shows it."""
    summary: str
    procedures: tuple[Procedure, ...]
    seeds: int
    seeds_source: str
    report: str
    """What ``study report`` makes: ``tables`` (Tables 1, 4, 5 beside the paper's values),
    ``curves`` (success curves and the final-success table), ``tsne`` (Figure 7) or
    ``learning`` (which tasks each procedure learns and how fast, `salctl.reports.learning`,
    with success and return curves per task)."""
    scale_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Scale name -> fields this study sets over that scale's configuration (a study of ours
    with a budget of its own)."""


@dataclass(frozen=True)
class Scale:
    name: str
    summary: str
    config: dict[str, Any]
    """The base configuration, written as a config file is (``preset:`` and overrides)."""
    tasks: tuple[str, ...] | None
    """The task set of every study at this scale (None: every task of the paper's domains)."""


def _sal(key: str, label: str, alignment: str, ratio: str = "50-50",
         paper_column: str | None = None) -> Procedure:
    return Procedure(key, label, "sal", alignment, ratio, PAPER_DOMAINS, paper_column)


KITCHEN_TASKS = ("slide-cabinet", "light-switch", "microwave", "bottom-right-burner",
                 "right-hinge-cabinet")
"""The kitchen study's tasks: the slide cabinet and light switch (the paper's Table 5: 14.9M,
about 117k steps), the microwave (76.8M), the bottom-right burner (6.4M) and the right hinge
door (the paper's "Top Left Hinge Cabinet", 125.9M; docs/domains.md)."""


def _kitchen(task: str, reward: str | None = None) -> Procedure:
    """The single-domain learner on one kitchen task, on the current reward or ``reward``."""
    if reward is None:
        from salctl.envs.registry import DOMAINS

        return Procedure(task, f"Single domain, kitchen v{DOMAINS['fk'].reward_version}",
                         "single", "unique", domains=("fk",), paper_column="single",
                         tasks=(f"fk/{task}",))
    return Procedure(f"{task}-v{reward}", f"Single domain, kitchen v{reward}", "single", "unique",
                     domains=("fk",), tasks=(f"fk/{task}",),
                     config={"reward_versions": {"fk": reward}})


_SINGLES = (
    Procedure("single-mw", "Single domain", "single", "unique", domains=("mw",), paper_column="single"),
    Procedure("single-fk", "Single domain", "single", "unique", domains=("fk",), paper_column="single"),
)

V2_TASKS = ("mw/drawer-close-v3", "mw/reach-v3", "fk/slide-cabinet", "fk/light-switch")
"""The second table1 study's tasks, two per domain that single-domain learners bring to 90% at
its budget: drawer-close (the cpu table1 study: 3 of 3 seeds by 17k env steps) and reach (the
paper's 17.1M), the slide cabinet and the light switch (the kitchen study: 3 of 3 seeds each,
35-50k and 60-100k env steps). Drawer-close and the slide cabinet are a pair the manual
alignment aligns; reach and the light switch keep IDs of their own here (the light switch's
partner, push, is not trained)."""


def _v2(proc: Procedure) -> Procedure:
    """``proc`` on the second table1 study's tasks of its domains."""
    return replace(proc, tasks=tuple(t for t in V2_TASKS if t.split("/", 1)[0] in proc.domains))

STUDIES: dict[str, Study] = {
    s.name: s
    for s in (
        Study(
            "fig2", "Figure 2, section 4.2",
            "SAL against the padded baselines, before any alignment: unique IDs, 50/50",
            (
                Procedure("sal", "SAL", "sal", "unique"),
                Procedure("pad-heads", "Padded inputs, action heads", "pad-heads", "unique"),
                Procedure("pad-max", "Padded inputs, largest action space", "pad-max", "unique"),
                Procedure("trans-max", "Translation layers, largest action space", "trans-max", "unique"),
            ),
            2, "appendix D: 2 seeds", "curves",
        ),
        Study(
            "fig3", "Figure 3a-c, section 4.3-4.4",
            "SAL under two random task alignments and the manual one, 50/50",
            (
                _sal("random-0", "random-0", "random-0"),
                _sal("random-1", "random-1", "random-1"),
                _sal("manual", "MTA", "manual"),
            ),
            3, "Figure 3 caption: 3 seeds", "curves",
        ),
        Study(
            "fig6", "Figure 6, appendix G",
            "SAL under three further random alignments (random-2..4), 50/50",
            (
                _sal("random-2", "random-2", "random-2"),
                _sal("random-3", "random-3", "random-3"),
                _sal("random-4", "random-4", "random-4"),
            ),
            3, "read as Figure 3's: 3 training seeds for each further alignment", "curves",
        ),
        Study(
            "table1", "Tables 1, 4 and 5, sections 4.4-4.5",
            "single-domain baselines against SAL with the manual alignment at 50/50, High FK, High MW",
            (
                *_SINGLES,
                _sal("50-50", "FK&MW(50/50)", "manual", "50-50", "50-50"),
                _sal("high-fk", "High FK", "manual", "high-fk", "high-fk"),
                _sal("high-mw", "High MW", "manual", "high-mw", "high-mw"),
            ),
            3, "the tables' values are 3-seed means (docs/protocol.md); appendix D says 2",
            "tables",
        ),
        Study(
            "table1-v2", "Tables 1, 4 and 5 again, in the paper's early regime (ours)",
            "table1's procedures and SAL at 50/50 with one joint optimizer step (the control for "
            "the per-domain updates' extra trunk steps), on two tasks per domain that single "
            "learners bring to 90%, 128 samples of each task per gradient step, up to 120k env "
            "steps, the paper's ratio schedule",
            tuple(_v2(p) for p in (
                *_SINGLES,
                _sal("50-50", "FK&MW(50/50)", "manual", "50-50", "50-50"),
                _sal("high-fk", "High FK", "manual", "high-fk", "high-fk"),
                _sal("high-mw", "High MW", "manual", "high-mw", "high-mw"),
                Procedure("joint-50-50", "FK&MW(50/50), joint step", "sal", "manual", "50-50",
                          config={"sac": {"actor_update": "joint"}}),
            )),
            3, "the tables' values are 3-seed means (docs/protocol.md)", "tables",
            scale_config={"cpu": {
                "sac": {"batch_size": 256},  # 128 samples of each of a domain's two tasks
                # A run stops once every task has held 90% for two evaluations in a row (an
                # observer: the epochs kept are those of the run trained to 120k steps).
                # Evaluated every 10k env steps (1.28M samples of a task; the paper: every
                # 6.4M): ten kitchen episodes per task and evaluation cost as much as the
                # 5,000 steps of training between them.
                "train": {"epochs": 12, "steps_per_epoch": 10_000, "buffer_capacity": 120_000,
                          "stop_after_held": 2},
            }},
        ),
        Study(
            "fig7", "Figure 7, section 4.6",
            "t-SNE of a table1 SAL run's translation and trunk latents, first and last epoch",
            (_sal("50-50", "FK&MW(50/50)", "manual", "50-50"),),
            1, "one run: table1's SAL run at 50/50, seed 0", "tsne",
        ),
        Study(
            "kitchen", "ours, not the paper's: its Table 5 single-domain column",
            "single-domain SAC on one kitchen task per run, 128 samples of the task per "
            "gradient step, up to 150k env steps: which kitchen tasks learn, and how fast",
            (
                *(_kitchen(t) for t in KITCHEN_TASKS),
                _kitchen("slide-cabinet", "1"),
                _kitchen("slide-cabinet", "2"),
                _kitchen("light-switch", "2"),
                _kitchen("slide-cabinet", "3"),
                _kitchen("light-switch", "3"),
                _kitchen("slide-cabinet", "4"),
                _kitchen("light-switch", "4"),
                # The arm's start (version 5: reset noise on its joints) and its servos (6:
                # held against gravity as well), against the basin the version-4 learners
                # parked in; version 7, the current one, makes the action a target pose
                # (README in docs/studies/kitchen).
                _kitchen("slide-cabinet", "5"),
                _kitchen("slide-cabinet", "6"),
                # Exploration control (on version 4): SAC's target entropy 0 instead of -9 (-1 per action
                # dimension); the version-4 learners reached -9 by 25k steps, acting at the
                # action bounds with their shoulder at its joint limit (README in
                # docs/studies/kitchen).
                Procedure("slide-cabinet-entropy-0", "Single domain, target entropy 0", "single",
                          "unique", domains=("fk",), tasks=("fk/slide-cabinet",),
                          config={"sac": {"target_entropy_scale": 0.0},
                                  "reward_versions": {"fk": "4"}}),
            ),
            3, "ours: one seed of each task first, then 3 seeds of those that learn", "learning",
            scale_config={"cpu": {
                "sac": {"batch_size": 128},
                # A learned task stops after two evaluations in a row at 90% (an observer:
                # the epochs kept are those of the run trained to 150k steps).
                "train": {"epochs": 30, "steps_per_epoch": 5000, "buffer_capacity": 150_000,
                          "stop_after_held": 2},
            }},
        ),
    )
}

# Every scale trains the same tasks in every study, so a scale's figures compare. The cpu task
# set comes from single-task probes at its budget (docs/studies/table1-cpu/README.md): drawer-close
# and reach are the Meta-World tasks the single-domain learner brings to 90% within 40k steps
# (door-open and window-close do not); the slide cabinet is drawer-close's manual partner, the
# pair the paper shows moving most (Table 5), and the microwave the kitchen task with the most
# return. Reach and the microwave keep IDs of their own: their partners are not trained.
_CPU_TASKS = ("mw/drawer-close-v3", "mw/reach-v3", "fk/microwave", "fk/slide-cabinet")

SCALES: dict[str, Scale] = {
    s.name: s
    for s in (
        Scale(
            "mini", "seconds per run: the mini preset on one aligned pair (tests, CI)",
            {"preset": "mini"}, ("mw/drawer-close-v3", "fk/slide-cabinet"),
        ),
        Scale(
            "cpu", "a 2-core machine: 2 x 256 networks, 40k env steps per task, four tasks",
            {
                "preset": "cpu",
                "sac": {"batch_size": 256},
                "train": {"epochs": 8, "steps_per_epoch": 5000, "eval_episodes": 10,
                          "max_episode_steps": 500, "buffer_capacity": 100_000,
                          "latent_states": 64},
            },
            _CPU_TASKS,
        ),
        Scale(
            "paper", "the paper preset on all twenty tasks (GPU hours per run)",
            {"preset": "paper"}, None,
        ),
    )
}


def get_study(name: str) -> Study:
    if name not in STUDIES:
        raise SalctlError(f"unknown study {name!r}; valid studies: {', '.join(STUDIES)}")
    return STUDIES[name]


def get_scale(name: str) -> Scale:
    if name not in SCALES:
        raise SalctlError(f"unknown scale {name!r}; valid scales: {', '.join(SCALES)}")
    return SCALES[name]


def check_seeds(seeds: int | None, study: Study) -> int:
    """The study's seed count, or ``seeds`` when given (at least 1)."""
    if seeds is None:
        return study.seeds
    if seeds < 1:
        raise SalctlError(f"--seeds must be at least 1, not {seeds}")
    return seeds


def procedure_tasks(scale: Scale, proc: Procedure) -> tuple[str, ...]:
    """The task keys a procedure trains at a scale."""
    return tuple(_tasks(scale, proc).split(","))


def _tasks(scale: Scale, proc: Procedure) -> str:
    from salctl.envs.registry import DOMAINS

    if proc.tasks is not None:
        return ",".join(proc.tasks)
    every = scale.tasks or tuple(f"{d}/{t}" for d in PAPER_DOMAINS for t in DOMAINS[d].tasks)
    return ",".join(t for t in every if t.split("/", 1)[0] in proc.domains)


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s fields, sections (``train:``, ...) merged field by field."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def study_config(study: Study, scale: Scale) -> dict[str, Any]:
    """The configuration every procedure of ``study`` starts from at ``scale``."""
    return _merged(scale.config, study.scale_config.get(scale.name, {}))


def _grid(study: Study, scale: Scale, proc: Procedure) -> dict[str, Any]:
    out: dict[str, Any] = {"arch": proc.arch, "alignment": proc.alignment, "ratio": proc.ratio,
                           "tasks": _tasks(scale, proc)}
    if proc.config:
        out = {"config": _merged(study_config(study, scale), proc.config), **out}
    return out


def spec(study: Study, scale: Scale, seeds: int) -> dict[str, Any]:
    """The sweep spec of ``study`` at ``scale``: the study's config at that scale, seeds
    0..seeds-1, one grid per procedure (`salctl.sweep.parse_spec` reads it)."""
    return {
        "config": study_config(study, scale),
        "seed": list(range(seeds)),
        "grids": [_grid(study, scale, p) for p in study.procedures],
    }


def spec_yaml(study: Study, scale: Scale, seeds: int) -> str:
    """`spec` as a YAML file that says what made it."""
    import yaml

    head = (f"# salctl study {study.name} ({study.source}) at scale {scale.name}, {seeds} seed(s).\n"
            f"# Run it with `salctl sweep FILE` or `salctl study run {study.name} --scale {scale.name}`.\n")
    return head + yaml.safe_dump(spec(study, scale, seeds), sort_keys=False, width=100)


def plan_procedure(study: Study, scale: Scale, proc: Procedure, seeds: Sequence[int],
                   device: str = "cpu", allow_oversize: bool = True) -> list:
    """The checked `salctl.plan.RunPlan` of each seed of ``proc`` of ``study`` at ``scale``."""
    from salctl.sweep import plan

    grid = {"config": [study_config(study, scale)], "seed": list(seeds),
            **{k: [v] for k, v in _grid(study, scale, proc).items()}}
    return plan(grid, f"{scale.name}/{proc.key}", device, allow_oversize)


def procedure_hash(config: dict[str, Any]) -> str:
    """What the runs of one procedure share: the hash of a stored config without its seed."""
    from salctl.config import config_dict_hash

    return config_dict_hash({k: v for k, v in config.items() if k != "seed"})


def procedure_hashes(study: Study, scale: Scale) -> dict[str, str]:
    """procedure_hash -> procedure key, for every procedure of ``study`` at ``scale``."""
    return {procedure_hash(c): key for key, c in procedure_configs(study, scale).items()}


def procedure_configs(study: Study, scale: Scale) -> dict[str, dict[str, Any]]:
    """Procedure key -> the configuration its runs store (``RunConfig.to_dict``, seed 0)."""
    return {p.key: plan_procedure(study, scale, p, [0])[0].config.to_dict()
            for p in study.procedures}


def _as_stored(config: dict[str, Any], stored: dict[str, Any]) -> dict[str, Any]:
    """``config`` with only the fields ``stored`` has, section by section: the configuration
    as a run stored before later fields existed would have written it."""
    return {k: _as_stored(v, stored[k]) if isinstance(v, dict) and isinstance(stored[k], dict)
            else v for k, v in config.items() if k in stored}


def missing_fields(config: dict[str, Any], stored: dict[str, Any], prefix: str = "") -> list[str]:
    """The fields of ``config`` that ``stored`` lacks, dotted (``train.ratio_ramp_steps``)."""
    out = []
    for k, v in config.items():
        if k not in stored:
            out.append(prefix + k)
        elif isinstance(v, dict) and isinstance(stored[k], dict) and k in ("net", "sac", "train"):
            out += missing_fields(v, stored[k], f"{prefix}{k}.")
    return out


def runs_by_scale(store, study: Study, aside: dict[str, list[dict[str, Any]]] | None = None
                  ) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """Scale -> procedure key -> the runs of ``store`` that belong to it at that scale
    (`salctl.db.ResultsDB.get_run` dicts, in creation order), for every scale at which the
    store holds at least one run of ``study``. Each run's configuration is read once.

    A run belongs to a procedure when its stored configuration is the procedure's on every field
    it stores: a run stored before a field existed (``reward_versions``,
    ``train.ratio_ramp_steps``) still belongs to the study it was run for, and trained as
    `salctl.config.RunConfig.from_dict` reads it (`missing_fields` names what it lacks). Runs
    that store a field with another value never match, and reports never put runs of different
    stored configurations in one column.

    Once the store holds a run of the study at a scale that stores today's configuration whole
    (what `salctl study run` trains: it never resumes an older one), the study at that scale is
    those runs alone, and the older ones are set aside (listed in ``aside[scale]`` when
    ``aside`` is given): one measurement of the study, never two mixed."""
    wanted = {scale: procedure_configs(study, SCALES[scale]) for scale in SCALES}
    exact: dict[str, dict[str, list[dict[str, Any]]]] = {}
    older: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for summary in store.list_runs():
        run = store.get_run(summary["run_id"])
        h = procedure_hash(run["config"])
        for scale, configs in wanted.items():
            for key, config in configs.items():
                if procedure_hash(_as_stored(config, run["config"])) == h:
                    whole = procedure_hash(config) == h
                    procs = (exact if whole else older).setdefault(
                        scale, {p.key: [] for p in study.procedures})
                    procs[key].append(run)
                    break
    out = {}
    for s in SCALES:
        if s in exact:
            out[s] = exact[s]
            if aside is not None and s in older:
                aside[s] = [r for runs in older[s].values() for r in runs]
        elif s in older:
            out[s] = older[s]
    return out


def code_versions(runs: Sequence[dict[str, Any]]) -> dict[str, list[str]]:
    """The code each run was trained by (its recorded ``salctl_commit``, else its
    ``salctl_source`` hash, else ``unrecorded`` for a run stored before runs recorded their
    code) -> the run ids trained by it."""
    out: dict[str, list[str]] = {}
    for r in runs:
        v = r.get("versions") or {}
        code = v.get("salctl_commit") or v.get("salctl_source") or "unrecorded"
        if code.endswith("+dirty"):  # a dirty checkout: the source hash tells its states apart
            code = f"{code} ({v.get('salctl_source', '?')})"
        out.setdefault(code, []).append(r["run_id"])
    return out


@dataclass(frozen=True)
class TimeLeft:
    """What a study's unfinished runs will cost at the pace its recorded epochs set."""

    seconds: float
    """Run-seconds left, every unfinished run trained to its last epoch."""
    runs: int
    """The unfinished runs (and planned runs not created) that ``seconds`` counts."""
    unknown: int
    """Those of procedures with no recorded epoch on their tasks: not counted."""


def time_left(procedures: Sequence[dict[str, Any]], walls: dict[str, list[float]],
              tasks: dict[str, tuple[str, ...]], epochs: int | None) -> TimeLeft:
    """The run-seconds a study still needs at its recorded pace. ``procedures`` are `salctl
    study status`'s rows (each procedure's runs and missing seeds), ``walls`` each run's epoch
    wall times (`ResultsDB.epoch_walls`), ``tasks`` each procedure's tasks, ``epochs`` a run's
    planned epochs (None: not known, and the runs not created are not counted). A run's pace is its own mean epoch where it has one, else its
    procedure's, else that of every recorded epoch of runs on the same tasks (the procedures of
    one study at one scale share networks and batch sizes, so the tasks set the cost). A run
    trained to its end is assumed, so a run that stops once its tasks hold costs less."""
    def mean(values: list[float]) -> float | None:
        return sum(values) / len(values) if values else None

    by_proc = {row["procedure"]: [w for r in row["runs"] for w in walls.get(r["run_id"], [])]
               for row in procedures}
    by_tasks: dict[tuple[str, ...], list[float]] = {}
    for key, values in by_proc.items():
        by_tasks.setdefault(tasks[key], []).extend(values)
    seconds, counted, unknown = 0.0, 0, 0
    for row in procedures:
        key = row["procedure"]
        pace = mean(by_proc[key]) or mean(by_tasks[tasks[key]])
        left = [(r["epochs_planned"] - r["epochs_done"], mean(walls.get(r["run_id"], [])))
                for r in row["runs"] if r["status"] != "completed"]
        left += [(epochs, None)] * len(row["missing_seeds"])
        for n, own in left:
            if (own or pace) is None or n is None:
                unknown += 1
                continue
            seconds += n * (own or pace)
            counted += 1
    return TimeLeft(seconds, counted, unknown)


def estimate_study(study: Study, scale: Scale, seeds: int, workers: int = 1,
                   budget_s: float = 0.5, on_procedure=None, *, calibrate: bool = True,
                   recalibrate: bool = False, cache_dir: str | None = None) -> dict[str, Any]:
    """What the study costs here: each procedure's dry-run estimate (`salctl.estimate`, calibrated
    on this machine with the threads a sweep of ``workers`` gives each run, or taken from the
    calibration cache), and the study's wall time with ``workers`` runs at once, longest runs
    first onto the least-loaded worker. Where the workers outnumber the cores, they share them.
    The times hold for a machine that runs nothing else: ``load_at_calibration`` is the highest
    load average (one minute) at which the procedures' times were measured, so a plan
    calibrated beside other work says so; ``calibration`` says how many came from the cache and
    when the oldest and newest were measured. With ``calibrate`` off nothing is measured and
    every time is None (``recalibrate``: measured again, whatever the cache holds; ``cache_dir``:
    the cache's directory, `salctl.estimate.estimate`'s)."""
    import os

    from salctl.estimate import estimate

    cores = os.cpu_count() or 1
    threads = max(1, cores // max(1, workers))
    procs = []
    for proc in study.procedures:
        planned = plan_procedure(study, scale, proc, [0])[0]
        est = estimate(planned, budget_s, calibrate=calibrate, recalibrate=recalibrate,
                       threads=threads, cache_dir=cache_dir)
        total = None if est["wall_time_s"] is None else est["wall_time_s"]["total"]
        procs.append({"procedure": proc.key, "label": proc.label, "runs": seeds,
                      "tasks": est["tasks"], "gradient_steps": est["gradient_steps"],
                      "evaluations": est["evaluations"],
                      "samples_per_task_epoch": est["samples_per_task_epoch"],
                      "wall_time_s": total, "estimate": est})
        if on_procedure is not None:
            on_procedure(proc.key)
    out = {
        "study": study.name, "scale": scale.name, "seeds": seeds, "workers": workers,
        "cores": cores, "threads_per_run": threads, "runs": len(procs) * seeds,
        "gradient_steps": sum(p["gradient_steps"] * seeds for p in procs),
        "run_time_s": None, "wall_time_s": None, "procedures": procs,
        "load_at_calibration": None, "calibration": None,
    }
    if not calibrate:
        return out
    times = sorted((p["wall_time_s"] for p in procs for _ in range(seeds)), reverse=True)
    loads = [0.0] * max(1, workers)
    for t in times:
        loads[loads.index(min(loads))] += t
    share = max(1.0, workers / cores)
    cals = [p["estimate"]["calibration"] for p in procs]
    measured_loads = [c["load_at_calibration"] for c in cals if c["load_at_calibration"] is not None]
    stamps = sorted(c["measured_at"] for c in cals)
    out.update({
        "run_time_s": sum(times), "wall_time_s": max(loads) * share,
        "load_at_calibration": max(measured_loads) if measured_loads else None,
        "calibration": {"cached": sum(c["source"] == "cache" for c in cals),
                        "measured": sum(c["source"] == "measured" for c in cals),
                        "oldest": stamps[0] if stamps else None,
                        "newest": stamps[-1] if stamps else None},
    })
    return out
