"""A study's figure or table from the results database (``salctl study report``).

Table studies (``table1``) give the paper's Tables 1, 4 and 5 with the paper's published value
beside ours in every cell: rows in the paper's order, the paper's task names beside our keys
(`salctl/data/paper_tables.yaml`), each of our cells the mean over the seeds that reached the
threshold with n/N, as `salctl report tables` computes it (`salctl.reports.tables`), and per
task whether the procedures rank as in the paper: which procedure learned the task first
(fewest samples; one that never learned it ranks last). Figure studies give the success curves
of their procedures (`salctl.reports.curves`) and the final-success table; ``fig7`` draws the
t-SNE of its run (`salctl.reports.tsne`). Columns and lines carry the study's names for its
procedures (the paper's), not the generic labels.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from salctl.errors import SalctlError
from salctl.studies import Study

__all__ = ["PaperTable", "StudyTable", "long_form", "paper_tables", "render_md", "render_per_seed",
           "study_tables"]


@dataclass(frozen=True)
class PaperRow:
    paper: str
    """The paper's task name."""
    task: str
    values: dict[str, float]
    """Paper column key (``single``, ``50-50``, ``high-fk``, ``high-mw``) -> millions."""


@dataclass(frozen=True)
class PaperTable:
    name: str
    title: str
    domain: str
    rows: tuple[PaperRow, ...]
    total: dict[str, float]


@cache
def paper_tables() -> tuple[dict[str, str], dict[str, PaperTable]]:
    """The paper's column names and its Tables 4 and 5, from the package data."""
    import yaml

    text = resources.files("salctl").joinpath("data/paper_tables.yaml").read_text()
    data = yaml.safe_load(text)
    columns = {str(k): str(v) for k, v in data["columns"].items()}
    tables = {}
    for name, t in data["tables"].items():
        rows = tuple(
            PaperRow(r["paper"], r["task"], {c: float(r[c]) for c in columns}) for r in t["rows"]
        )
        tables[name] = PaperTable(name, t["title"], t["domain"], rows,
                                  {c: float(t["total"][c]) for c in columns})
    return columns, tables


@dataclass
class StudyTable:
    """One table of a table study: rows (paper name, task), columns (procedure labels)."""

    name: str
    title: str
    rows: list[tuple[str, str]]
    headers: list[str]
    """Our column labels, in the study's order."""
    paper_columns: list[str | None]
    """Each header's column key in the paper's tables (None: the paper has none)."""
    ours: dict[tuple[str, str], tuple[float | None, int, int]] = field(default_factory=dict)
    """(task, header) -> (millions or None if untrained, seeds, seeds reached)."""
    paper: dict[tuple[str, str], float] = field(default_factory=dict)
    """(task, header) -> the paper's millions."""
    peaks: dict[tuple[str, str], list[float]] = field(default_factory=dict)
    """(task, header) -> each seed's best evaluation success, in seed order."""
    steps: dict[tuple[str, str], float | None] = field(default_factory=dict)
    """(task, header) -> thousands of env steps of the task to the threshold, mean over the
    seeds that reached it (None: none did)."""
    per_seed: dict[tuple[str, str], list[tuple[int, float | None, float | None]]] = field(
        default_factory=dict)
    """(task, header) -> (seed, millions of samples, thousands of env steps) at each seed's
    first evaluation at the threshold (None: the seed never reached it), in seed order: the
    values the means above are taken over."""
    threshold: float = 0.9

    def reachable(self) -> tuple[float, tuple[str, str] | None]:
        """The highest threshold every trained cell reaches on at least one seed, and the cell
        that sets it (None: no cell trained yet): the threshold at which no cell reads 0 for
        want of success alone."""
        best = [(max(v), key) for key, v in self.peaks.items() if v]
        return min(best) if best else (0.0, None)

    def ranking(self, task: str, paper: bool, env_steps: bool = False) -> list[str]:
        """Headers ordered by who learned ``task`` first (ours ``env_steps``: by env steps, not
        samples), among those `_values` ranks; those that never did (0) are left out."""
        return [h for _, h in sorted(self._values(task, paper, env_steps))]

    def _values(self, task: str, paper: bool, env_steps: bool) -> list[tuple[float, str]]:
        """(value, header) of the procedures both sides can rank on ``task``: the paper's (a
        control of ours has no place in its order) with a run of the task (one not trained yet
        has no place in ours); a value of 0 (never learned) ranks nowhere."""
        values = []
        for h, pc in zip(self.headers, self.paper_columns, strict=True):
            if pc is None or self.ours.get((task, h), (None,))[0] is None:
                continue
            v = (self.paper.get((task, h)) if paper else self.steps.get((task, h)) if env_steps
                 else self.ours[task, h][0])
            if v:
                values.append((v, h))
        return values

    def firsts(self, task: str, paper: bool, env_steps: bool = False) -> list[str]:
        """Every header tied for the least value of ``task`` (in the study's order; empty: none
        learned it). Evaluations come every few thousand env steps, so procedures often reach
        the threshold at the same evaluation: a tie must not be broken by the labels' order."""
        values = self._values(task, paper, env_steps)
        if not values:
            return []
        least = min(v for v, _ in values)
        return [h for v, h in values if math.isclose(v, least, rel_tol=1e-9)]

    def agreement(self, task: str) -> str:
        """``yes``: our sole first learner (by the paper's measure) is the paper's, or neither
        side learned it; ``tied``: the paper's first ties with others for our first; ``no``."""
        ours, theirs = self.firsts(task, False), self.firsts(task, True)
        if ours == theirs:
            return "yes"
        return "tied" if theirs and set(theirs) <= set(ours) else "no"

    def agrees(self, task: str) -> bool:
        """Our first learner is the paper's, alone (both: none learned it)."""
        return self.agreement(task) == "yes"

    def common(self) -> list[str]:
        """The tasks that every procedure with a run reached on some seed: a mean over these
        cannot reward a procedure for learning less, as a sum that adds 0 for a task never
        reached does."""
        trained = self.trained_headers()
        return [t for _, t in self.rows if trained and all(self.ours[t, h][2] for h in trained)]

    def trained_headers(self) -> list[str]:
        """The headers with a run of some task of the table."""
        return [h for h in self.headers if any(self.ours[t, h][0] is not None for _, t in self.rows)]


def study_tables(study: Study, sel, labels: dict[str, str], threshold: float) -> list[StudyTable]:
    """Table 1 (every task), then one table per domain (4: Meta-World, 5: the kitchen), of the
    selection ``sel`` (`salctl.reports.selection.select` over the study's runs) whose runs
    ``labels`` maps to procedure labels."""
    from salctl.reports.tables import PAPER_THRESHOLD, check_threshold, first_reach

    check_threshold(threshold)
    columns, paper = paper_tables()
    procs = study.procedures
    headers = list(dict.fromkeys(p.label for p in procs))
    paper_cols = [next(p.paper_column for p in procs if p.label == h) for h in headers]
    reach = first_reach(sel.frame, threshold)
    took = first_reach(sel.frame, threshold, "task_env_steps")
    peak = sel.frame.groupby(["run_id", "task"])["success_rate"].max().to_dict()
    runs_of: dict[str, list] = {h: [] for h in headers}
    for col in sel.columns:
        for r in col.runs:
            runs_of[labels[r.run_id]].append(r)
    trained = set(sel.tasks)
    pct = f"{threshold * 100:g}%"

    def fill(name: str, title: str, rows: list[tuple[str, str]]) -> StudyTable:
        t = StudyTable(name, title, rows, headers, paper_cols, threshold=threshold)
        values = {row.task: row.values for pt in paper.values() for row in pt.rows}
        for _, task in rows:
            for h, pc in zip(headers, paper_cols, strict=True):
                runs = sorted((r for r in runs_of[h] if task in r.tasks), key=lambda r: r.seed)
                evaluated = [r for r in runs if (r.run_id, task) in peak]
                t.peaks[task, h] = [float(peak[r.run_id, task]) for r in evaluated]
                t.per_seed[task, h] = [(r.seed, reach.get((r.run_id, task)), took.get((r.run_id, task)))
                                       for r in evaluated]
                # The cell's means are over the seeds it lists that reached the threshold.
                got = [m for _, m, _ in t.per_seed[task, h] if m is not None]
                steps = [k for _, _, k in t.per_seed[task, h] if k is not None]
                value = (sum(got) / len(got) if got else 0.0) if runs else None
                t.ours[task, h] = (value, len(runs), len(got))
                t.steps[task, h] = sum(steps) / len(steps) if steps else None
                if pc is not None and task in values:
                    t.paper[task, h] = values[task][pc]
        return t

    # The paper's values are at 90%: a table at another threshold says so in its title.
    paper_at = ("" if threshold == PAPER_THRESHOLD
                else f", ours at {pct} where the paper's are at {PAPER_THRESHOLD * 100:g}%")
    what = (f"millions of the task's samples consumed by gradient updates up to its first "
            f"evaluation with success >= {pct}, then thousands of its env steps (ours: means over "
            f"the seeds that reached it, n/N; - where none did), the paper's value beside "
            f"each{paper_at}")
    out = []
    every = [(f"{row.paper} ({pt.domain.upper()})", row.task)
             for pt in paper.values() for row in pt.rows if row.task in trained]
    if every:
        out.append(fill("table1", f"Table 1: {what}", every))
    for pt in paper.values():
        rows = [(row.paper, row.task) for row in pt.rows if row.task in trained]
        if rows:
            out.append(fill(pt.name, f"{pt.title.split(':')[0]}: {what}", rows))
    return out


def _m(v: float | None) -> str:
    from salctl.reports.tables import millions

    return millions(v)


def _k(v: float) -> str:
    from salctl.reports.tables import thousands

    return thousands(v)


def render_md(tables: list[StudyTable]) -> str:
    """Markdown: per procedure our value (n/N) and the paper's; the rank columns last."""
    parts = []
    for t in tables:
        head = ["paper task", "task"]
        for h, pc in zip(t.headers, t.paper_columns, strict=True):
            head += [h] + (["paper"] if pc else [])
        head += ["first (ours)", "first (ours, env steps)", "first (paper)", "as paper"]
        lines = [f"### {t.name}: {t.title}", "", "| " + " | ".join(head) + " |",
                 "|" + "|".join(["---", "---"] + ["---:"] * (len(head) - 6) + ["---"] * 4) + "|"]
        sums = {h: [0.0, 0.0] for h in t.headers}
        reached_tasks = {h: 0 for h in t.headers}
        trained_tasks = {h: 0 for h in t.headers}
        for paper_name, task in t.rows:
            row = [paper_name, f"`{task}`"]
            for h, pc in zip(t.headers, t.paper_columns, strict=True):
                value, seeds, reached = t.ours[task, h]
                if value is None:
                    row.append("-")
                elif not reached:
                    row.append(f"- ({reached}/{seeds})")
                else:
                    row.append(f"{_m(value)} / {_k(t.steps[task, h])} ({reached}/{seeds})")
                sums[h][0] += value or 0.0
                trained_tasks[h] += value is not None
                reached_tasks[h] += bool(reached)
                if pc:
                    row.append(_m(t.paper.get((task, h))))
                    sums[h][1] += t.paper.get((task, h), 0.0)
            row += [_names(t.firsts(task, False)), _names(t.firsts(task, False, env_steps=True)),
                    _names(t.firsts(task, True)), t.agreement(task)]
            lines.append("| " + " | ".join(row) + " |")
        total = [f"total, the paper's sum ({len(t.rows)} task{'s' * (len(t.rows) != 1)})", ""]
        reached_row = ["tasks reached", ""]
        for h, pc in zip(t.headers, t.paper_columns, strict=True):
            total.append(_m(sums[h][0]) if trained_tasks[h] else "-")  # no run: no sum
            reached_row.append(f"{reached_tasks[h]}/{trained_tasks[h]}")
            if pc:
                total.append(_m(sums[h][1]))
                reached_row.append(str(sum(bool(t.paper.get((task, h))) for _, task in t.rows)))
        agree = sum(t.agrees(task) for _, task in t.rows)
        tied = sum(t.agreement(task) == "tied" for _, task in t.rows)
        total += ["", "", "", f"{agree}/{len(t.rows)}" + (f" ({tied} tied)" if tied else "")]
        reached_row += ["", "", "", ""]
        lines.append("| " + " | ".join(total) + " |")
        lines.append("| " + " | ".join(reached_row) + " |")
        common = t.common()
        if common:
            n = len(t.trained_headers())
            which = ("every procedure" if n == len(t.headers)
                     else f"every procedure with a run ({n} of {len(t.headers)})")
            mean_row = [f"mean over the tasks {which} reached ({len(common)} of {len(t.rows)})", ""]
            for h, pc in zip(t.headers, t.paper_columns, strict=True):
                cells = [t.ours[task, h][0] for task in common]
                steps = [t.steps.get((task, h)) for task in common]
                mean_row.append("-" if any(v is None for v in cells) else
                                f"{_m(sum(cells) / len(cells))} / {_k(sum(steps) / len(steps))}")
                if pc:
                    mean_row.append(_m(sum(t.paper.get((task, h), 0.0) for task in common) / len(common)))
            lines.append("| " + " | ".join(mean_row + ["", "", "", ""]) + " |")
        parts.append("\n".join(lines) + "\n\n" + render_peaks(t) + "\n" + render_per_seed(t))
    return "\n".join(parts)


def _names(headers: list[str]) -> str:
    """A rank cell: the first learner, those tied for first joined by ``=``, or ``none``."""
    return " = ".join(headers) or "none"


def render_peaks(t: StudyTable) -> str:
    """How close each cell came: every seed's best evaluation success, and the highest
    threshold every cell reaches on some seed."""
    lines = [f"Best evaluation success per seed ({t.name}):", "",
             "| task | " + " | ".join(t.headers) + " |", "|---|" + "---|" * len(t.headers)]
    for _, task in t.rows:
        cells = [", ".join(f"{v:.1f}" for v in t.peaks.get((task, h), [])) or "-" for h in t.headers]
        lines.append(f"| `{task}` | " + " | ".join(cells) + " |")
    level, cell = t.reachable()
    if cell is not None:
        trained = sum(bool(t.peaks.get((task, h))) for _, task in t.rows for h in t.headers)
        cells = len(t.rows) * len(t.headers)
        which = "every cell" if trained == cells else f"every trained cell ({trained} of {cells})"
        lines += ["", f"Highest threshold {which} reaches on at least one seed: {level:.1f} "
                      f"(`{cell[0]}` under {cell[1]})." if level > 0 else
                  f"`{cell[0]}` under {cell[1]} never succeeded on any seed, so no threshold "
                  f"above 0 is reached by {which}."]
    return "\n".join(lines) + "\n"


def render_per_seed(t: StudyTable) -> str:
    """Each seed's thousands of env steps to its first evaluation at the threshold, ``never``
    where it did not reach it: the values behind each cell's mean and n/N."""
    pct = f"{t.threshold * 100:g}%"
    lines = [f"Env steps of the task to its first evaluation at {pct}, per seed ({t.name}; "
             f"seed: steps, never where the seed did not reach it):", "",
             "| task | " + " | ".join(t.headers) + " |", "|---|" + "---|" * len(t.headers)]
    for _, task in t.rows:
        cells = [", ".join(f"{seed}: {'never' if k is None else _k(k)}"
                           for seed, _, k in t.per_seed.get((task, h), [])) or "-" for h in t.headers]
        lines.append(f"| `{task}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def long_form(tables: list[StudyTable]) -> list[dict[str, Any]]:
    """One object per (table, task, procedure): ours in both measures (``value``: millions of
    samples; ``env_steps_k``: thousands of env steps), the paper's value and the rank check
    (``first_*``: every procedure tied for first, empty where none learned the task;
    ``as_paper``: `StudyTable.agreement`)."""
    rows = []
    for t in tables:
        for paper_name, task in t.rows:
            first_ours, first_paper = t.firsts(task, False), t.firsts(task, True)
            by_steps = t.firsts(task, False, env_steps=True)
            for h in t.headers:
                value, seeds, reached = t.ours[task, h]
                rows.append({
                    "table": t.name, "task": task, "paper_task": paper_name, "procedure": h,
                    "value": value, "env_steps_k": t.steps.get((task, h)), "seeds": seeds,
                    "seeds_reached": reached,
                    "peak_success": t.peaks.get((task, h), []),
                    "per_seed": [{"seed": seed, "value": m, "env_steps_k": k}
                                 for seed, m, k in t.per_seed.get((task, h), [])],
                    "paper_value": t.paper.get((task, h)),
                    "first_ours": first_ours, "first_ours_env_steps": by_steps,
                    "first_paper": first_paper, "as_paper": t.agreement(task),
                })
    return rows


def to_json(tables: list[StudyTable]) -> str:
    return json.dumps(long_form(tables), indent=2, allow_nan=False) + "\n"


def write(tables: list[StudyTable], out: Path) -> list[Path]:
    """``table1.md`` ... and ``tables.json`` under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for t in tables:
        p = out / f"{t.name}.md"
        p.write_text(render_md([t]))
        paths.append(p)
    p = out / "tables.json"
    p.write_text(to_json(tables))
    return [*paths, p]


def relabel(sel, labels: dict[str, str]) -> None:
    """Give every column of ``sel`` the study's label of its runs' procedure."""
    for col in sel.columns:
        names = {labels[r.run_id] for r in col.runs}
        if len(names) != 1:  # cannot happen: a column is one configuration
            raise SalctlError(f"a report column mixes procedures {sorted(names)}")
        col.label = names.pop()
