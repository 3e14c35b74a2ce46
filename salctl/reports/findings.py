"""Findings: the paper's claims about Tables 4 and 5 and section 4.4, measured on a study's runs.

Each claim compares two procedures of the ``table1`` study on some tasks: a treated one (50/50,
High FK, High MW) against the single-domain learner of each task's domain. A run's score on a
claim is its area under a learning curve, averaged over the claim's tasks: the mean over its
evaluations of the success rate (``success AUC``, 0 to 1) or of the mean return (``return
AUC``, which shows learning before any success), over the epochs that every compared run
has finished. The finding is the difference of the mean
scores over seeds, treated minus single, with a 95% percentile bootstrap interval that draws
each procedure's seeds with replacement, apart (the runs of two procedures are not paired),
every resample enumerated where the seeds are few, and the exact permutation test's two-sided
p-value (`salctl.reports.exact`). The verdict rests on the test, not the interval: the finding
agrees with the paper when p <= 0.05 and the difference lies on the paper's side, goes against
it on the other side, and is inconclusive when p > 0.05. Seed counts that cannot reach p <=
0.05 (3 against 3: the smallest exact p is 0.10) get no verdict, and the text says so. With
fewer than two seeds on either side there is no interval, and where both sides score the same
on every seed (no success on either, say) the verdict says they are equal. The third and fourth
measures are the tables' own: the samples consumed by gradient updates up to the first
evaluation at the threshold success, and the env steps of the task to it, each summed over the
claim's tasks, over the seeds that reached it in every one (fewer is faster). A run stopped once
every task held the threshold ends the areas' window, not the steps' (`_windows`), unless the
threshold is above the 90% it stopped at (`_completed`).

Controls (`CONTROLS`) are comparisons of ours that the paper makes no claim about, so they
have no side to agree with: ``joint-step`` measures ``table1-v2``'s SAL at 50/50 with one joint
optimizer step against SAL at 50/50 with per-domain steps, over all tasks and task by task.
Under per-domain updates the shared trunk takes one Adam step per domain per gradient step;
under the joint step one, as the single-domain learner does; a SAL advantage over single that
the joint step loses is the extra trunk steps'. A control's verdict says which side is higher
(or needs fewer), under the same test. `claims_for` picks the claims and controls a study can
measure.

`compare` asks the same of any runs, with no claim to test: every procedure against the
single-domain learner, task by task (``salctl report compare``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from salctl.errors import SalctlError
from salctl.reports.exact import compare_seeds, no_verdict
from salctl.reports.tables import PAPER_THRESHOLD, check_threshold, first_reach
from salctl.status import RunStatus

__all__ = ["CLAIMS", "CONTROLS", "METRICS", "Claim", "Comparison", "Finding", "claims_for", "compare",
           "findings", "render_md"]

METRICS = {"success_rate": "success AUC", "mean_return": "return AUC"}


@dataclass(frozen=True)
class Claim:
    key: str
    claim: str
    """The paper's claim, in short."""
    source: str
    treated: str
    """The treated procedure's key in the study."""
    tasks: tuple[str, ...]
    """Task keys, or domain names standing for every task of that domain the study trains."""
    sign: int
    """+1: the paper has the treated procedure learn faster than the baseline; -1: slower; 0: a
    control of ours, on which the paper says nothing."""
    baseline: str | None = None
    """The baseline procedure's key; None: the single-domain learner of each task's domain."""
    per_task: bool = False
    """Also measure the claim on each of its tasks by itself."""

    @property
    def baseline_name(self) -> str:
        return self.baseline or "single"


CLAIMS = (
    Claim("alignment-alone", "manual alignment alone (50/50) slows learning against single",
          "section 4.4", "50-50", ("mw", "fk"), -1),
    Claim("high-fk-kitchen", "High FK speeds the kitchen (159.9M samples in all against 582.4M single)",
          "Table 5", "high-fk", ("fk",), +1),
    Claim("slide-cabinet-high-mw", "the slide cabinet learns faster under High MW than single (fastest of the four: 4.3M against 14.9M)",
          "Table 5", "high-mw", ("fk/slide-cabinet",), +1),
    Claim("drawer-close-high-fk", "drawer-close learns faster under High FK than single (fastest of the four: 2.4M against 6.4M)",
          "Table 4", "high-fk", ("mw/drawer-close-v3",), +1),
)

CONTROLS = (
    Claim("joint-step", "one joint optimizer step against per-domain steps (SAL at 50/50)",
          "control, ours", "joint-50-50", ("mw", "fk"), 0, baseline="50-50", per_task=True),
)


def claims_for(procedures) -> tuple[Claim, ...]:
    """The paper's claims and our controls whose procedures are all among ``procedures`` (a
    study's procedure keys); the paper's claims on single-domain baselines need only their
    treated procedure (a study without a domain's single learner says so in its findings)."""
    keys = set(procedures)
    return tuple(c for c in (*CLAIMS, *CONTROLS)
                 if c.treated in keys and (c.baseline is None or c.baseline in keys))


def _expand(claim: Claim, study_tasks: list[str]) -> list[tuple[Claim, list[str]]]:
    """The claim on its tasks among ``study_tasks``, then, with ``per_task``, on each alone."""
    tasks = [t for t in study_tasks if t in claim.tasks or t.split("/", 1)[0] in claim.tasks]
    if not tasks:
        return []
    out = [(claim, tasks)]
    if claim.per_task and len(tasks) > 1:
        out += [(replace(claim, claim=f"{claim.claim}: {t}"), [t]) for t in tasks]
    return out


@dataclass(frozen=True)
class Finding:
    claim: str
    source: str
    metric: str
    tasks: list[str]
    epochs: int
    """The areas are over epochs 1..epochs, the ones every compared run has."""
    treated: str
    treated_seeds: list[int]
    single_seeds: list[int]
    treated_mean: float | None
    single_mean: float | None
    difference: float | None
    low: float | None
    high: float | None
    verdict: str
    p: float | None = None
    """The exact permutation test's two-sided p-value (None: no test)."""
    smallest_p: float | None = None
    """The least p-value the two seed counts allow (0.10 for 3 against 3)."""
    note: str = ""
    """On a samples-to-the-threshold row: where env steps to it point the other way, and why."""
    baseline: str = "single"
    """What the treated procedure is measured against: ``single`` (the single-domain learner of
    each task's domain) or a procedure's key (a control's)."""


def _side_rows(frame, runs: dict[str, tuple[str, int]], procedures: set[str], tasks: list[str],
               upto: int):
    """The rows of one side of a comparison (the runs of ``procedures``) on ``tasks`` through
    epoch ``upto``. A seed's score joins its runs' tasks (single-domain learners: one run per
    domain), so two runs of one seed on one task would be averaged or added as one seed: that is
    refused."""
    ids = [r for r, (p, _) in runs.items() if p in procedures]
    f = frame[frame["run_id"].isin(ids) & frame["task"].isin(tasks) & (frame["epoch"] <= upto)]
    twice = f.groupby(["seed", "task"])["run_id"].unique()
    twice = twice[twice.map(len) > 1]
    if len(twice):
        (seed, task), ids = next(iter(twice.items()))
        raise SalctlError(f"runs {', '.join(sorted(ids))} are both seed {seed} of {task} on one "
                          f"side of a comparison ({', '.join(sorted(procedures))}): select one "
                          "run per seed and task")
    return f


def _scores(frame, runs: dict[str, tuple[str, int]], procedures: set[str], tasks: list[str],
            metric: str, upto: int) -> dict[int, float]:
    """Seed -> the mean over ``tasks`` of each task's area under the curve up to epoch
    ``upto``, for the runs of ``procedures`` (a seed counts only when every task has a run of
    that seed)."""
    f = _side_rows(frame, runs, procedures, tasks, upto)
    if f.empty:
        return {}
    area = f.groupby(["seed", "task"])[metric].mean()
    out = {}
    for seed, per_task in area.groupby(level="seed"):
        if len(per_task) == len(tasks):
            out[int(seed)] = float(per_task.mean())
    return out


def _reach_scores(frame, runs: dict[str, tuple[str, int]], procedures: set[str], tasks: list[str],
                  threshold: float, upto: int, measure: str = "samples_updated") -> dict[int, float]:
    """Seed -> the task's samples (millions) consumed by gradient updates up to its first
    evaluation at ``threshold`` success (the paper's Tables 1, 4 and 5 measure), or with
    ``measure`` ``task_env_steps`` its env steps (thousands), summed over ``tasks``, for the
    runs of ``procedures`` through epoch ``upto``; a seed counts only when it reached the
    threshold in every task."""
    ids = [r for r, (p, _) in runs.items() if p in procedures]
    f = _side_rows(frame, runs, procedures, tasks, upto)
    reach = first_reach(f, threshold, measure)
    seeds = {r: s for r, (_, s) in runs.items() if r in ids}
    out: dict[int, list[float]] = {}
    for (run, _task), value in reach.items():
        out.setdefault(seeds[run], []).append(value)
    return {s: float(sum(v)) for s, v in out.items() if len(v) == len(tasks)}


def _completed(sel, threshold: float | None = None) -> set[str]:
    """The run ids of ``sel`` whose first evaluations at ``threshold`` are final: runs trained
    to their end, and those stopped once every task had held 90% (`salctl.status.RunStatus`),
    unless ``threshold`` is above 90%: such a run stopped before it could reach it, so it counts
    as a run still training, whose last epoch ends the window."""
    above = threshold is not None and threshold > PAPER_THRESHOLD
    return {r.run_id for c in sel.columns for r in c.runs
            if r.status == RunStatus.COMPLETED and not (above and r.held)}


def _windows(frame, ids: list[str], completed: set[str]) -> tuple[int, int]:
    """The last epoch the areas cover and the last the steps to the threshold may count, for
    the compared runs ``ids``.

    Areas cover the epochs every compared run has, so a run still training, or one that
    stopped early once every task held the threshold (``train.stop_after_held``), ends the
    window for all. A first evaluation at the threshold is final once a run is complete: an
    early stop comes after it, so only the runs still training end the second window."""
    last = frame[frame["run_id"].isin(ids)].groupby("run_id")["epoch"].max()
    if not len(last):
        return 0, 0
    going = last[[r not in completed for r in last.index]]
    return int(last.min()), int(going.min() if len(going) else last.max())


def _samples_name(threshold: float) -> str:
    return f"samples to {threshold * 100:g}% (M)"


def _steps_name(threshold: float) -> str:
    return f"env steps to {threshold * 100:g}% (k)"


def _reach_metrics(threshold: float) -> list[tuple[str, str]]:
    """The two measures to the threshold: (measure column, metric name)."""
    return [("samples_updated", _samples_name(threshold)),
            ("task_env_steps", _steps_name(threshold))]


def _disagree(rows: list) -> None:
    """Where the samples and env steps to the threshold of one comparison point different ways
    (one difference below zero, the other above), say why on the samples row."""
    by = {}
    for i, r in enumerate(rows):
        key = (getattr(r, "claim", None), getattr(r, "task", None), r.treated if hasattr(r, "treated")
               else r.procedure)
        by.setdefault(key, {})[r.metric.split(" to ")[0]] = i
    for names in by.values():
        if "samples" not in names or "env steps" not in names:
            continue
        s, e = rows[names["samples"]], rows[names["env steps"]]
        if s.difference is None or e.difference is None or s.difference * e.difference >= 0:
            continue
        # Both sides take one gradient step per env step, so a task's samples per env step
        # is its share of each batch: fewer samples but more env steps means a smaller share.
        fewer = s.difference < 0
        share = "smaller" if fewer else "larger"
        note = (f"the measures disagree: {'fewer' if fewer else 'more'} samples but "
                f"{'more' if fewer else 'fewer'} env steps than {s.baseline}; its "
                f"{share} share of each batch consumes {'fewer' if fewer else 'more'} of the "
                f"task's samples per env step")
        rows[names["samples"]] = replace(s, note=note)


EQUAL = "equal: every seed of both sides scores the same"
NOT_FINITE = "no test: a seed's score is not finite (a NaN or infinite value in its records)"


@dataclass(frozen=True)
class _Judged:
    low: float | None = None
    high: float | None = None
    p: float | None = None
    smallest_p: float | None = None
    side: int | None = None
    """+1 / -1: treated above / below at p <= ALPHA; None: ``verdict`` says why not."""
    verdict: str | None = None


def _judge(t: np.ndarray, c: np.ndarray) -> _Judged:
    """The exact bootstrap interval of ``t`` minus ``c``, the exact permutation p-value, and the
    side the test comes down on (`salctl.reports.exact`); or a verdict in words where there is
    none: too few seeds, both sides the same number on every seed (no success on either side,
    say, where a zero-width interval is no evidence either way), seed counts that cannot reach
    p <= 0.05, or a p-value above it."""
    if not (np.isfinite(t).all() and np.isfinite(c).all()):
        return _Judged(verdict=NOT_FINITE)
    if t.size < 2 or c.size < 2:
        return _Judged(verdict="too few seeds for an interval")
    if np.all(t == t[0]) and np.all(c == t[0]):
        return _Judged(0.0, 0.0, 1.0, None, verdict=EQUAL)
    test = compare_seeds(t, c)
    if test.side == 0:
        return _Judged(test.low, test.high, test.p, test.smallest_p,
                       verdict=no_verdict(test, t.size, c.size))
    return _Judged(test.low, test.high, test.p, test.smallest_p, test.side)


def findings(sel, procedure_of: dict[str, str], study_tasks: list[str],
             claims: tuple[Claim, ...] = CLAIMS, threshold: float = PAPER_THRESHOLD) -> list[Finding]:
    """Every claim, by each metric, on the runs of ``sel`` (`salctl.reports.tables.Selection`);
    ``procedure_of`` maps each run id to its procedure key in the study. Beside the two areas,
    the samples to ``threshold`` success (the tables' own measure; fewer is faster) and the env
    steps to it, over the seeds that reached it in every task of the claim."""
    frame = sel.frame
    seeds = frame.groupby("run_id")["seed"].first().to_dict()
    runs = {r: (p, int(seeds[r])) for r, p in procedure_of.items() if r in seeds}
    ran = {p for p, _ in runs.values()}
    completed = _completed(sel, threshold)
    out = []
    for claim, tasks in (e for c in claims for e in _expand(c, study_tasks)):
        singles = ({claim.baseline} if claim.baseline else
                   {f"single-{t.split('/', 1)[0]}" for t in tasks})
        ids = [r for r, (p, _) in runs.items() if p in singles | {claim.treated}]
        area_upto, reach_upto = _windows(frame, ids, completed)
        for metric, name in [*METRICS.items(), *_reach_metrics(threshold)]:
            if metric not in METRICS:  # samples or env steps to the threshold: fewer is faster
                upto = reach_upto
                treated = _reach_scores(frame, runs, {claim.treated}, tasks, threshold, upto, metric)
                single = _reach_scores(frame, runs, singles, tasks, threshold, upto, metric)
                faster = -1
            else:
                upto = area_upto
                treated = _scores(frame, runs, {claim.treated}, tasks, metric, upto)
                single = _scores(frame, runs, singles, tasks, metric, upto)
                faster = 1
            t, c = np.array(list(treated.values())), np.array(list(single.values()))
            diff = _mean(t) - _mean(c) if _mean(t) is not None and _mean(c) is not None else None
            low = high = p = least = None
            if not t.size or not c.size:
                lacking, keys = ((claim.treated, {claim.treated}) if not t.size
                                 else (claim.baseline_name, singles))
                verdict = (f"no seed of {lacking} reached {threshold * 100:g}% in every task"
                           if metric not in METRICS and keys & ran else f"no finished run of {lacking} yet")
            else:
                j = _judge(t, c)
                low, high, p, least = j.low, j.high, j.p, j.smallest_p
                verdict = j.verdict or _side(claim, j.side, faster, name)
            out.append(Finding(
                claim.claim, claim.source, name, tasks, upto, claim.treated, sorted(treated), sorted(single),
                _mean(t), _mean(c), diff, low, high, verdict, p, least, baseline=claim.baseline_name))
    _disagree(out)
    return out


def _mean(x: np.ndarray) -> float | None:
    """The mean of the seeds' scores; None where there are none, or one is not finite (the
    JSON the reports write has no NaN)."""
    return float(x.mean()) if x.size and np.isfinite(x).all() else None


def _side(claim: Claim, side: int, faster: int, metric: str) -> str:
    """The verdict of a test that came down on ``side`` (+1: the treated side higher): against
    the paper's direction, or for a control (no direction) which side is higher or needs fewer;
    ``faster`` is +1 where higher is faster (an area), -1 where fewer is (steps to a threshold)."""
    if claim.sign:
        return "agrees with the paper" if side * claim.sign * faster > 0 else "against the paper"
    return f"{claim.treated} {_more_less(side, faster, metric)} than {claim.baseline_name}"


def _more_less(side: int, faster: int, metric: str) -> str:
    """``higher`` / ``lower`` for an area, ``more`` / ``fewer`` and the unit for a count."""
    if faster > 0:
        return "higher" if side > 0 else "lower"
    return f"{'more' if side > 0 else 'fewer'} {metric.split(' to ')[0]}"


def _f(v: float | None, metric: str) -> str:
    if v is None:
        return "-"
    text = (f"{v:.3f}" if metric == "success AUC" else f"{v:.2f}" if metric.startswith("samples")
            else f"{v:.1f}" if metric.startswith("env steps") else f"{v:.0f}")
    return text.lstrip("-") if float(text) == 0 else text  # no "-0"


def _difference(r: Finding | Comparison) -> str:
    """The difference cell of a Markdown row: the difference and its interval, if any."""
    ci = "" if r.low is None or r.verdict == EQUAL else f" [{_f(r.low, r.metric)}, {_f(r.high, r.metric)}]"
    return _f(r.difference, r.metric) + ci


def _verdict(r: Finding | Comparison) -> str:
    return f"{r.verdict}; {r.note}" if r.note else r.verdict


def _p(r: Finding | Comparison) -> str:
    return "-" if r.p is None else f"{r.p:.3f}"


def preamble(title: str, threshold: float, baseline: str) -> str:
    """What a findings or comparison file's columns mean, above its table: a reader may open
    the file alone."""
    pct = f"{threshold * 100:g}%"
    return (f"# {title}\n\n"
            f"Each row: the treated procedure minus {baseline} by one measure. `success AUC` and "
            f"`return AUC` are the means over evaluations of the success rate and the mean "
            f"return, through the `epochs` every compared run has; `samples to {pct} (M)` and "
            f"`env steps to {pct} (k)` count the task's samples consumed by gradient updates "
            f"(the paper's measure) and its env steps up to its first evaluation at {pct}, "
            f"summed over the row's tasks, over the seeds that reached it in every one (fewer is "
            f"faster). The interval is the exact 95% bootstrap over seeds, each procedure's "
            f"seeds resampled apart; p is the exact two-sided permutation p-value. A verdict "
            f"needs p <= 0.05, which 3 seeds against 3 cannot reach (the smallest exact p is "
            f"0.10). salctl's docs/protocol.md, \"The paper's studies\", gives every rule.\n\n")


def render_md(rows: list[Finding]) -> str:
    """The findings as one Markdown table."""
    lines = [
        "| claim (source) | metric | tasks | epochs | treated (seeds) | baseline (seeds) | difference [95% CI] | p | verdict |",
        "|---|---|---|---:|---|---|---|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.claim} ({r.source}) | {r.metric} | {', '.join(r.tasks)} | {r.epochs} | "
            f"{r.treated} {_f(r.treated_mean, r.metric)} ({len(r.treated_seeds)}) | "
            f"{r.baseline} {_f(r.single_mean, r.metric)} ({len(r.single_seeds)}) | {_difference(r)} | {_p(r)} | "
            f"{_verdict(r)} |")
    return "\n".join(lines) + "\n"


def to_dicts(rows: list[Finding] | list[Comparison]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


@dataclass(frozen=True)
class Comparison:
    """One procedure against the single-domain learner on one task, by one metric."""

    task: str
    metric: str
    epochs: int
    """The areas are over epochs 1..epochs, the ones every compared run has."""
    procedure: str
    seeds: list[int]
    single_seeds: list[int]
    mean: float | None
    single_mean: float | None
    difference: float | None
    """None where a score is not finite (``NOT_FINITE``)."""
    low: float | None
    high: float | None
    verdict: str
    p: float | None = None
    """The exact permutation test's two-sided p-value (None: no test)."""
    smallest_p: float | None = None
    """The least p-value the two seed counts allow."""
    note: str = ""
    """On a samples-to-the-threshold row: where env steps to it point the other way, and why."""
    baseline: str = "single"
    """The baseline's architecture."""


def compare(sel, baseline: str = "single", threshold: float | None = None) -> list[Comparison]:
    """Every procedure of ``sel`` (`salctl.reports.tables.Selection`) against the procedure of
    architecture ``baseline`` on each task both trained: the areas under its success and return
    curves (module docstring), and with ``threshold`` the samples to that success over the seeds
    that reached it, procedure minus baseline, with a 95% bootstrap interval over seeds. Tasks
    no baseline run trained are left out."""
    if threshold is not None:
        check_threshold(threshold)
    frame = sel.frame
    base = [c for c in sel.columns if c.arch == baseline]
    completed = _completed(sel, threshold)
    out = []
    for task in sel.tasks:
        singles = [r for c in base for r in c.runs_with(task)]
        if not singles:
            continue
        for col in sel.columns:
            mine = col.runs_with(task) if col.arch != baseline else []
            if not mine:
                continue
            runs = {r.run_id: ("treated", r.seed) for r in mine}
            runs.update({r.run_id: ("single", r.seed) for r in singles})
            area_upto, reach_upto = _windows(frame[frame["task"] == task], list(runs), completed)
            metrics = [*METRICS.items()] + (_reach_metrics(threshold) if threshold else [])
            for metric, name in metrics:
                upto = area_upto if metric in METRICS else reach_upto
                if metric not in METRICS:
                    t = _reach_scores(frame, runs, {"treated"}, [task], threshold, upto, metric)
                    c = _reach_scores(frame, runs, {"single"}, [task], threshold, upto, metric)
                    if not t or not c:
                        continue  # no seed of a side reached it: the tables say so
                else:
                    t = _scores(frame, runs, {"treated"}, [task], metric, upto)
                    c = _scores(frame, runs, {"single"}, [task], metric, upto)
                tv, cv = np.array(list(t.values())), np.array(list(c.values()))
                j = _judge(tv, cv)
                verdict = j.verdict or (
                    f"{_more_less(j.side, 1 if metric in METRICS else -1, name)} than {baseline}")
                out.append(Comparison(task, name, upto, col.label, sorted(t), sorted(c),
                                      _mean(tv), _mean(cv),
                                      None if j.verdict == NOT_FINITE else _mean(tv) - _mean(cv), j.low, j.high, verdict, j.p,
                                      j.smallest_p, baseline=baseline))
    _disagree(out)
    return out


def render_compare_md(rows: list[Comparison], baseline: str = "single") -> str:
    """The comparisons as one Markdown table."""
    lines = [
        f"| task | metric | epochs | procedure (seeds) | {baseline} (seeds) | difference [95% CI] | p | verdict |",
        "|---|---|---:|---|---|---|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r.task}` | {r.metric} | {r.epochs} | {r.procedure} {_f(r.mean, r.metric)} "
            f"({len(r.seeds)}) | {_f(r.single_mean, r.metric)} ({len(r.single_seeds)}) | "
            f"{_difference(r)} | {_p(r)} | {_verdict(r)} |")
    return "\n".join(lines) + "\n"
