"""The paper's Tables 1, 4 and 5 and the final-success table, from the results database.

A *procedure* is what a table column stands for: a configuration, its seeds the runs. Runs
whose stored configurations differ in any field but ``seed`` are different procedures, except
runs that differ only in a task set that does not overlap (the single-domain baseline is trained
once per domain), which share a column, each task's value coming from the runs that trained it.
A column is labelled with the paper's name, followed by the fields that differ from its preset
(``High FK, train.ratio_ramp=0.5``); `salctl.reports.selection` has the rules. The settings
every column of a table has (``sac.batch_size=256`` in each label of a CPU study) are said once
above it, on an ``All procedures: ...`` line (in a CSV file a ``#`` line before the header, in
LaTeX the caption), and its headers keep what tells the columns apart. Only finished
epochs are in the database, so runs of any status count, with the epochs they finished; a run
with none is left out.

A task's value under one run is the millions of that task's samples consumed by gradient
updates (``samples_updated``, cumulative) at the first evaluation epoch with
``success_rate >= threshold``: the paper's C x GS x BS in its general form (paper appendix D;
docs/protocol.md, "Evaluation cadence and the tables' C x GS x BS"). A cell is the mean over the
runs that reached the threshold, shown with how many did (n/N), then the task's env steps to it
in thousands: ``1.1 / 16.7k (3/3)``. Where no run reached it the cell reads ``- (0/N)``, where
the procedure did not train the task ``-``. A task never reached counts 0 in the paper's total,
which sums each column (so it rewards learning less); below it every table says how many tasks
each column reached and the mean over the tasks every column reached. JSON and CSV give a
never-reached task's value as the paper's 0 with its 0/N (and no env steps); CSV gives each
column's env steps (thousands) in a column of its own, ``<label> env steps (k)``.

JSON (long form, for scripts) is one list of objects. Every row, in every table, names its
column: ``procedure`` (the column's whole label), ``config_hash``, ``arch``, ``alignment`` and
``ratio``, and says ``shared_settings``, the settings every column of its table shares ("" if
none). ``config_hash`` is the hash of the configuration the column's runs share, the stored
config without ``seed`` and ``tasks``, hashed as `salctl.config.RunConfig.config_hash` hashes a
config (`salctl.config.config_dict_hash`: 16 hex digits): the same in every row and table of one
column, and different for columns whose configurations differ (two columns share it only when
their task sets alone differ, and overlap). Table ``table1`` and each domain's table
(``table4`` Meta-World, ``table5`` Franka Kitchen, ``table-<name>`` a plugin domain's) add
``{"task", "seeds", "seeds_reached", "value"}`` with ``task`` a task key or ``total`` and
``value`` in millions (null where the procedure did not train the task); a total row's
``seeds`` is the number of runs in the column, its ``seeds_reached`` null, and it adds
``tasks`` and ``tasks_reached`` (tasks with a nonzero value). Table ``success`` rows have
``value`` = mean over runs of the last finished epoch's success rate, ``seeds_reached`` = runs
whose final success is >= the threshold, and ``std`` (population), ``min``, ``max``; its
aggregate rows have ``task`` = ``iqm:<domain>`` (``iqm:mw``, ``iqm:fk``, ...) or ``iqm:all``, ``value`` the IQM over
(run, task) final successes, ``ci_low`` and ``ci_high`` its 95% stratified-bootstrap interval
and ``tasks`` the tasks pooled.
"""

from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from salctl.archs import ARCHS
from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.reports.names import MANUAL, METHOD, procedure_label, shared_settings
from salctl.reports.selection import Column, RunInfo, Selection, select

__all__ = [
    "FORMATS",
    "Column",
    "RunInfo",
    "Selection",
    "build_tables",
    "procedure_label",
    "render",
    "select",
    "table_names",
]

FORMATS = ("md", "csv", "latex", "json")


def table_names() -> tuple[str, ...]:
    """Table 1, one table per registered domain (the paper's Tables 4 and 5), success."""
    return ("table1", *(d.table for d in DOMAINS.values()), "success")


# -- the tables ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One table value: millions of samples (None: task not trained), n reached of N runs."""

    value: float | None
    seeds: int
    reached: int
    bold: bool = False
    steps: float | None = None
    """Thousands of the task's env steps at its first evaluation at the threshold, mean over
    the seeds that reached it (None: none did, or the task was not trained)."""


@dataclass
class Table:
    """Rows are task keys (plus ``total`` or ``iqm:*`` rows), columns are procedures."""

    name: str
    title: str
    tasks: list[str]
    columns: list[Column]
    headers: list[str]
    cells: dict[tuple[str, str], Cell]
    totals: dict[str, tuple[float, int, int]] = field(default_factory=dict)
    """header -> (sum of values, tasks the column trained, tasks with a nonzero value). The sum
    is the paper's total, which adds 0 for a task never reached and so rewards learning less."""
    success: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    aggregates: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    common: list[str] = field(default_factory=list)
    """The tasks every column trained and reached on some seed: the honest total is the mean
    over these (`common_mean`), beside the tasks each column reached."""
    common_mean: dict[str, tuple[float, float]] = field(default_factory=dict)
    """header -> (mean samples, mean env steps in thousands) over `common`."""


REACH_MEASURES = {"samples_updated": 1e6, "task_env_steps": 1e3}
"""The two measures of how fast a task reached the threshold, each with its display unit: the
paper's, millions of the task's samples consumed by gradient updates, and thousands of the
task's env steps. A procedure that gives a domain a smaller share of each batch consumes fewer of
its samples per env step, so it can read faster in samples and not in env steps."""


def first_reach(frame: Any, threshold: float,
                measure: str = "samples_updated") -> dict[tuple[str, str], float]:
    """(run, task) -> ``measure`` (`REACH_MEASURES`, in its display unit: millions of samples,
    thousands of env steps) at the first epoch with success >= threshold."""
    hit = frame[frame["success_rate"] >= threshold].sort_values("epoch")
    first = hit.groupby(["run_id", "task"], sort=False).first()
    unit = REACH_MEASURES[measure]
    return {k: float(v) / unit for k, v in first[measure].items()}


def threshold_table(
    name: str, title: str, tasks: list[str], cols: list[Column], headers: list[str],
    reach: dict[tuple[str, str], float], steps: dict[tuple[str, str], float] | None = None,
) -> Table:
    """The cells of a threshold table: ``reach`` (`first_reach`: millions of samples) and
    ``steps`` (thousands of env steps) per (run, task)."""
    steps = steps or {}
    cells: dict[tuple[str, str], Cell] = {}
    totals: dict[str, tuple[float, int, int]] = {}
    for col, head in zip(cols, headers, strict=True):
        total, trained, learned = 0.0, 0, 0
        for task in tasks:
            runs = col.runs_with(task)
            if not runs:
                cells[task, head] = Cell(None, 0, 0)
                continue
            values = [reach[r.run_id, task] for r in runs if (r.run_id, task) in reach]
            value = sum(values) / len(values) if values else 0.0
            took = [steps[r.run_id, task] for r in runs if (r.run_id, task) in steps]
            cells[task, head] = Cell(value, len(runs), len(values),
                                     steps=sum(took) / len(took) if took else None)
            total += value
            trained += 1
            learned += len(values) > 0
        totals[head] = (total, trained, learned)
    common = [t for t in tasks if all(cells[t, h].reached for h in headers)]
    means = {h: (sum(cells[t, h].value for t in common) / len(common),
                 sum(cells[t, h].steps or 0.0 for t in common) / len(common))
             for h in headers} if common else {}
    return Table(name, title, tasks, cols, headers, cells, totals, common=common,
                 common_mean=means)


def _mark_beats(table: Table, baseline: str) -> None:
    """Bold every value that beats the baseline column: nonzero and smaller than its value.
    A task the baseline never learned (0) is not marked, as in the paper's Table 1."""
    for task in table.tasks:
        base = table.cells[task, baseline].value
        for head in table.headers:
            cell = table.cells[task, head]
            if head != baseline and base and cell.value and cell.value < base:
                table.cells[task, head] = replace(cell, bold=True)


def _success_table(sel: Selection, threshold: float) -> Table:
    import numpy as np

    from salctl.reports.stats import stratified_bootstrap

    frame = sel.frame
    last = frame.sort_values("epoch").groupby(["run_id", "task"], sort=False).last()
    final = {k: float(v) for k, v in last["success_rate"].items()}
    cols = list(sel.columns)
    headers = [c.label for c in cols]
    success: dict[tuple[str, str], dict[str, Any]] = {}
    aggregates: dict[tuple[str, str], dict[str, Any]] = {}
    for col in cols:
        per_task: dict[str, np.ndarray] = {}
        for task in sel.tasks:
            runs = col.runs_with(task)
            if not runs:
                continue
            x = np.array([final[r.run_id, task] for r in runs])
            per_task[task] = x
            success[task, col.label] = {
                "mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()),
                "max": float(x.max()), "seeds": int(x.size),
                "seeds_reached": int((x >= threshold).sum()),
            }
        for domain in (*DOMAINS, "all"):
            scores = [v for t, v in per_task.items()
                      if domain == "all" or t.split("/", 1)[0] == domain]
            if not scores or (domain == "all" and len({t.split('/')[0] for t in per_task}) < 2):
                continue
            ci = stratified_bootstrap(scores)
            aggregates[f"iqm:{domain}", col.label] = {
                "value": ci.point, "ci_low": ci.low, "ci_high": ci.high, "tasks": len(scores),
                "seeds": len(col.runs),
            }
    title = (
        "Final success rate per task (last finished epoch): mean over runs, min-max in "
        "parentheses; IQM over (run, task) scores with its 95% stratified-bootstrap interval"
    )
    return Table("success", title, list(sel.tasks), cols, headers, {}, {}, success, aggregates)


from salctl.config import PAPER_THRESHOLD  # noqa: E402  (re-exported: reports read it here)


def check_threshold(threshold: float) -> float:
    """``threshold`` if it is a success rate a task can reach after its first evaluation."""
    if not 0.0 < threshold <= 1.0:
        raise SalctlError(f"--threshold must be in (0, 1], not {threshold}")
    return threshold


def build_tables(sel: Selection, threshold: float = PAPER_THRESHOLD) -> dict[str, Table]:
    """One table per domain (Tables 4, Meta-World, and 5, Franka Kitchen), Table 1 (every
    domain, against the single-domain baseline) and the final-success table, each present only
    when it has rows and columns."""
    check_threshold(threshold)
    reach = first_reach(sel.frame, threshold)
    steps = first_reach(sel.frame, threshold, "task_env_steps")
    pct = f"{threshold * 100:g}%"
    out: dict[str, Table] = {}
    for domain in DOMAINS.values():
        name, tasks = domain.table, sel.domain_tasks(domain.name)
        cols = [c for c in sel.columns if set(c.tasks) & set(tasks)]
        if tasks and cols:
            title = (
                f"Millions of {domain.label} task samples consumed by gradient updates "
                f"up to the first evaluation with success >= {pct}, then thousands of its env "
                f"steps: means over the seeds that reached it (n/N seeds); - where none did"
            )
            out[name] = threshold_table(name, title, tasks, cols, [c.label for c in cols], reach,
                                        steps)
    # Table 1: the single-domain baseline beside SAL with the manual alignment (paper Table 1).
    singles = [c for c in sel.columns if c.arch in ARCHS and ARCHS[c.arch].single_domain]
    sal = [c for c in sel.columns if c.arch == METHOD and c.alignment == MANUAL]
    sal = sal or [c for c in sel.columns if c.arch == METHOD]
    cols = singles + sal
    if cols:
        headers = [c.label for c in cols]  # one name per procedure in every table
        title = (
            f"Millions of each task's samples consumed by gradient updates up to the first "
            f"evaluation with success >= {pct}, then thousands of its env steps (n/N seeds); "
            f"- where none did"
        )
        table = threshold_table("table1", title, list(sel.tasks), cols, headers, reach, steps)
        if singles:
            table.title += "; bold: fewer samples than the single-domain baseline"
            _mark_beats(table, headers[0])
        out["table1"] = table
    out["success"] = _success_table(sel, threshold)
    return {k: out[k] for k in table_names() if k in out}


def _aggregate_rows() -> list[str]:
    """The success table's IQM rows: one per registered domain, then all tasks."""
    return [*(f"iqm:{d}" for d in DOMAINS), "iqm:all"]


# -- rendering -------------------------------------------------------------------------------

PROSE_WIDTH = 80
"""Characters per line of a markdown table: its caption and shared settings wrap at it, and a
table whose rows would pass it is printed as several, each with the task column and as many
procedure columns as fit (`_column_groups`)."""
_MD_BLOCK = re.compile(r"([-+*>#|]|\d+[.)])$")
"""A word that, first on a line, would start a list item, quote, heading or table row."""


def columns(table: Table) -> tuple[list[str], str]:
    """The table's column headers as md, LaTeX and CSV show them, without the settings every
    column shares (`salctl.labels.shared_settings`), and those settings ("" if none), which
    are said once above the table."""
    return shared_settings(table.headers)


def _prose(text: str, width: int = PROSE_WIDTH) -> str:
    """``text`` as markdown lines of at most ``width`` characters where its words allow, no line
    starting with a word that markdown would read as a block (``- where none did``)."""
    lines: list[list[str]] = [[]]
    for word in text.split():
        if lines[-1] and len(" ".join([*lines[-1], word])) > width:
            lines.append([])
        lines[-1].append(word)
    out = lines[:1]
    for line in lines[1:]:
        prev = out[-1]
        while line and _MD_BLOCK.match(line[0]):
            if len(prev) > 1 and not _MD_BLOCK.match(prev[-1]):
                line.insert(0, prev.pop())  # the word before comes down with it
            else:
                prev.append(line.pop(0))  # or it goes up, past the width
        if line:
            out.append(line)
    return "\n".join(" ".join(line) for line in out)


def thousands(v: float) -> str:
    """Thousands of env steps, ``k`` appended: 3 significant digits (53.3k), whole thousands
    with separators from 1,000k on (a paper-scale run's 1,050k, never ``1.05e+03k``)."""
    return f"{v:.3g}k" if abs(v) < 1000 else f"{v:,.0f}k"


def millions(v: float | None) -> str:
    """1 decimal as the paper (2.133M per epoch); small CPU-run values keep 3 digits."""
    if v is None:
        return "-"
    if v == 0 or v >= 1:
        return f"{v:.1f}"
    return f"{v:.3g}"


def _display_rows(table: Table, bold: tuple[str, str]) -> list[list[str]]:
    """Rows of display strings; ``bold`` = (open, close) marks."""
    rows = []
    if table.name == "success":
        for task in table.tasks:
            row = [task]
            for head in table.headers:
                s = table.success.get((task, head))
                row.append("-" if s is None else f"{s['mean']:.2f} ({s['min']:.2f}-{s['max']:.2f}, n={s['seeds']})")
            rows.append(row)
        for agg in _aggregate_rows():
            if not any((agg, h) in table.aggregates for h in table.headers):
                continue
            row = [f"IQM {agg.split(':')[1]}"]
            for head in table.headers:
                a = table.aggregates.get((agg, head))
                row.append("-" if a is None else f"{a['value']:.2f} [{a['ci_low']:.2f}, {a['ci_high']:.2f}]")
            rows.append(row)
        return rows
    for task in table.tasks:
        row = [task]
        for head in table.headers:
            c = table.cells[task, head]
            if c.value is None:
                row.append("-")
                continue
            if not c.reached:
                row.append(f"- ({c.reached}/{c.seeds})")
                continue
            text = millions(c.value)
            if c.bold:
                text = f"{bold[0]}{text}{bold[1]}"
            row.append(f"{text} / {thousands(c.steps)} ({c.reached}/{c.seeds})")
        rows.append(row)
    rows.append(["total (the paper's sum)", *[millions(table.totals[h][0]) for h in table.headers]])
    rows.append(["tasks reached", *[f"{table.totals[h][2]}/{table.totals[h][1]}"
                                    for h in table.headers]])
    if table.common:
        rows.append([f"mean, {len(table.common)} task(s) all reached",
                     *[f"{millions(table.common_mean[h][0])} / {thousands(table.common_mean[h][1])}"
                       for h in table.headers]])
    return rows


def _column_groups(cells: list[list[str]], width: int = PROSE_WIDTH) -> list[list[int]]:
    """The procedure columns (1 ..) of markdown rows ``cells`` (the header first) in runs that
    keep every row, the task column included, within ``width`` characters; a column wider than
    that on its own stands alone."""
    widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
    groups: list[list[int]] = [[]]
    used = widths[0] + 4  # "| task |"
    for i in range(1, len(widths)):
        if groups[-1] and used + widths[i] + 3 > width:
            groups.append([])
            used = widths[0] + 4
        groups[-1].append(i)
        used += widths[i] + 3
    return groups


def _md(table: Table) -> str:
    rows = _display_rows(table, ("**", "**"))
    names, shared = columns(table)
    cells = [["task", *names], *rows]
    lines = [f"### {table.name}", "", _prose(f"{table.title}."), ""]
    if shared:
        lines += [_prose(f"All procedures: {shared}."), ""]
    groups = _column_groups(cells)
    for n, group in enumerate(groups):
        if n:
            lines.append("")
        keep = [0, *group]
        lines.append("| " + " | ".join(cells[0][i] for i in keep) + " |")
        lines.append("|" + "|".join(["---"] + ["---:"] * len(group)) + "|")
        lines += ["| " + " | ".join(r[i] for i in keep) + " |" for r in cells[1:]]
    return "\n".join(lines) + "\n"


_TEX_SPECIAL = {"&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$", "{": r"\{", "}": r"\}"}


def _tex(s: str) -> str:
    return "".join(_TEX_SPECIAL.get(ch, ch) for ch in s)


def _latex(table: Table) -> str:
    rows = _display_rows(table, ("\x00", "\x01"))
    names, shared = columns(table)
    caption = f"{table.title}." + (f" All procedures: {shared}." if shared else "")

    def cell(s: str) -> str:
        return _tex(s).replace("\x00", r"\textbf{").replace("\x01", "}")

    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\small",
        f"\\caption{{{_tex(caption)}}}",
        f"\\label{{tab:{table.name}}}",
        r"\begin{tabular}{l" + "r" * len(table.headers) + "}",
        r"\toprule",
        " & ".join(["Task", *[_tex(h) for h in names]]) + r" \\",
        r"\midrule",
    ]
    n_body = len(table.tasks)
    for i, r in enumerate(rows):
        if i == n_body:
            lines.append(r"\midrule")
        lines.append(" & ".join(cell(x) for x in r) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def _csv(table: Table) -> str:
    """Machine-readable wide form: plain numbers, one value column and one n/N column each.
    Below the tasks, the rows the other formats have: ``total`` (the paper's sum), ``tasks
    reached`` (how many, then n/N of the tasks the column trained) and, when every column
    reached some task, ``mean, K task(s) all reached`` (millions of samples)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names, shared = columns(table)
    if shared:
        buf.write(f"# All procedures: {shared}\n")
    if table.name == "success":
        w.writerow(["task", *[f"{h} {k}" for h in names for k in ("mean", "min", "max", "seeds")]])
        for task in table.tasks:
            row: list[Any] = [task]
            for h in table.headers:
                s = table.success.get((task, h))
                row += ["", "", "", ""] if s is None else [repr(s["mean"]), repr(s["min"]), repr(s["max"]), s["seeds"]]
            w.writerow(row)
        for agg in _aggregate_rows():
            if any((agg, h) in table.aggregates for h in table.headers):
                row = [agg]
                for h in table.headers:
                    a = table.aggregates.get((agg, h))
                    row += ["", "", "", ""] if a is None else [repr(a["value"]), repr(a["ci_low"]), repr(a["ci_high"]), a["seeds"]]
                w.writerow(row)
        return buf.getvalue()
    w.writerow(["task", *[x for h in names for x in (h, f"{h} env steps (k)", f"{h} seeds")]])
    for task in table.tasks:
        row = [task]
        for h in table.headers:
            c = table.cells[task, h]
            row += (["", "", ""] if c.value is None else
                    [repr(c.value), "" if c.steps is None else repr(c.steps), f"{c.reached}/{c.seeds}"])
        w.writerow(row)
    w.writerow(["total", *[x for h in table.headers for x in (repr(table.totals[h][0]), "", "")]])
    w.writerow(["tasks reached", *[x for h in table.headers
                                   for x in (table.totals[h][2], "", f"{table.totals[h][2]}/{table.totals[h][1]}")]])
    if table.common:
        w.writerow([f"mean, {len(table.common)} task(s) all reached",
                    *[x for h in table.headers for x in (repr(table.common_mean[h][0]),
                                                        repr(table.common_mean[h][1]), "")]])
    return buf.getvalue()


def long_form(table: Table) -> list[dict[str, Any]]:
    """The table as JSON-ready objects (module docstring)."""
    rows: list[dict[str, Any]] = []
    shared = columns(table)[1]
    for col, head in zip(table.columns, table.headers, strict=True):
        base = {"table": table.name, "procedure": head, "config_hash": col.config_hash,
                "arch": col.arch, "alignment": col.alignment, "ratio": col.ratio,
                "shared_settings": shared}
        if table.name == "success":
            for task in table.tasks:
                s = table.success.get((task, head))
                if s is not None:
                    rows.append({**base, "task": task, "seeds": s["seeds"],
                                 "seeds_reached": s["seeds_reached"], "value": s["mean"],
                                 "std": s["std"], "min": s["min"], "max": s["max"]})
            for agg in _aggregate_rows():
                a = table.aggregates.get((agg, head))
                if a is not None:
                    rows.append({**base, "task": agg, "seeds": a["seeds"], "seeds_reached": None,
                                 "value": a["value"], "ci_low": a["ci_low"],
                                 "ci_high": a["ci_high"], "tasks": a["tasks"]})
            continue
        for task in table.tasks:
            c = table.cells[task, head]
            rows.append({**base, "task": task, "seeds": c.seeds, "seeds_reached": c.reached,
                         "value": c.value, "env_steps_k": c.steps})
        total, trained, learned = table.totals[head]
        mean = table.common_mean.get(head)
        rows.append({**base, "task": "total", "seeds": len(col.runs), "seeds_reached": None,
                     "value": total, "tasks": trained, "tasks_reached": learned,
                     "common_tasks": table.common, "common_mean": mean[0] if mean else None,
                     "common_mean_env_steps_k": mean[1] if mean else None})
    return rows


_RENDER = {"md": _md, "latex": _latex, "csv": _csv}
SUFFIX = {"md": "md", "csv": "csv", "latex": "tex", "json": "json"}


def render(table: Table, fmt: str) -> str:
    """One table as text in ``fmt`` (md, csv, latex, json)."""
    if fmt == "json":
        return json.dumps(long_form(table), indent=2, allow_nan=False) + "\n"
    if fmt not in _RENDER:
        raise SalctlError(f"unknown format {fmt!r}; valid formats: {', '.join(FORMATS)}")
    return _RENDER[fmt](table)


def render_all(tables: dict[str, Table], fmt: str) -> str:
    """Every table in one text: JSON one list of all rows, CSV blocks after ``# name`` lines."""
    if fmt == "json":
        rows = [r for t in tables.values() for r in long_form(t)]
        return json.dumps(rows, indent=2, allow_nan=False) + "\n"
    if fmt == "csv":
        return "\n".join(f"# {name}\n{render(t, fmt)}" for name, t in tables.items())
    return "\n".join(render(t, fmt) for t in tables.values())


def write_all(tables: dict[str, Table], fmt: str, out: Path) -> list[Path]:
    """One file per table under ``out`` (created): ``table1.md``, ``success.tex``, ..."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, table in tables.items():
        path = out / f"{name}.{SUFFIX[fmt]}"
        path.write_text(render(table, fmt))
        paths.append(path)
    return paths
