"""The paper's Tables 1, 4 and 5 and the final-success table, from the results database.

A *procedure* is what a table column stands for: runs with the same arch, alignment, ratio,
preset and task set are one procedure, its seeds the runs. Runs that differ only in a task set
that does not overlap (the single-domain baseline is trained once per domain) share a column,
each task's value coming from the runs that trained it. Only finished epochs are in the
database, so runs of any status count, with the epochs they finished; a run with none is left
out.

A task's value under one run is the millions of that task's samples consumed by gradient
updates (``samples_updated``, cumulative) at the first evaluation epoch with
``success_rate >= threshold``: the paper's C x GS x BS in its general form (DOMAIN.md "Reading
the paper's tables", paper appendix D). A cell is the mean over the runs that reached the
threshold, shown with how many did (n/N); 0 when none did, as the paper writes it. A total row
sums each column.

JSON (long form, for scripts) is one list of objects. Tables ``table1``, ``table4`` and
``table5`` have ``{"table", "task", "procedure", "arch", "alignment", "ratio", "seeds",
"seeds_reached", "value"}`` with ``task`` a task key or ``total`` and ``value`` in millions
(null where the procedure did not train the task); a total row's ``seeds`` is the number of
runs in the column, its ``seeds_reached`` null, and it adds ``tasks`` and ``tasks_reached``
(tasks with a nonzero value). Table ``success`` rows have ``value`` = mean over runs of the last
finished epoch's success rate, ``seeds_reached`` = runs whose final success is >= the threshold,
and ``std`` (population), ``min``, ``max``; its aggregate rows have ``task`` = ``iqm:mw``,
``iqm:fk`` or ``iqm:all``, ``value`` the IQM over (run, task) final successes, ``ci_low`` and
``ci_high`` its 95% stratified-bootstrap interval and ``tasks`` the tasks pooled.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from salctl.errors import SalctlError

__all__ = [
    "FORMATS",
    "TABLES",
    "Column",
    "RunInfo",
    "Selection",
    "build_tables",
    "procedure_label",
    "render",
    "select",
]

FORMATS = ("md", "csv", "latex", "json")
TABLES = ("table1", "table4", "table5", "success")
DOMAIN_NAMES = {"mw": "Meta-World", "fk": "Franka Kitchen"}
_ALIGNMENT_SHORT = {"manual": "MTA"}  # the paper's "manual task alignment" (Table 1)
_RATIO_LABELS = {"high-fk": "High FK", "high-mw": "High MW"}


# -- which runs, which procedures ------------------------------------------------------------


@dataclass(frozen=True)
class RunInfo:
    """One run that finished at least one epoch."""

    run_id: str
    seed: int
    status: str
    tasks: tuple[str, ...]


@dataclass
class Column:
    """One procedure as a table column: its config and its runs (seeds)."""

    label: str
    arch: str
    alignment: str
    ratio: str
    preset: str
    runs: list[RunInfo] = field(default_factory=list)

    @property
    def tasks(self) -> list[str]:
        seen: dict[str, None] = {}
        for r in self.runs:
            seen.update(dict.fromkeys(r.tasks))
        return list(seen)

    def runs_with(self, task: str) -> list[RunInfo]:
        return [r for r in self.runs if task in r.tasks]


def alignment_short(alignment: str) -> str:
    """``manual`` -> ``MTA`` (the paper's name); a YAML path -> its file stem; others as is."""
    if alignment in _ALIGNMENT_SHORT:
        return _ALIGNMENT_SHORT[alignment]
    if "/" in alignment or alignment.endswith((".yaml", ".yml")):
        return Path(alignment).stem
    return alignment


def procedure_label(arch: str, alignment: str, ratio: str, *, show_alignment: bool = False) -> str:
    """A column label like the paper's, from a procedure's config.

    ``single`` -> "Single domain"; ``sal`` with ratio 50-50 -> "FK&MW(50/50)", high-fk ->
    "High FK", high-mw -> "High MW", each followed by the alignment in parentheses when
    ``show_alignment`` (more than one alignment among the sal runs shown, e.g. "FK&MW(50/50)
    (MTA)"); anything else "arch / alignment / ratio", e.g. "pad-max / unique / 50-50".
    """
    if arch == "single":
        return "Single domain"
    if arch == "sal":
        base = "FK&MW(50/50)" if ratio == "50-50" else _RATIO_LABELS.get(ratio)
        if base is not None:
            return f"{base} ({alignment_short(alignment)})" if show_alignment else base
    return f"{arch} / {alignment_short(alignment)} / {ratio}"


def table1_label(col: Column, show_alignment: bool) -> str:
    """Table 1's headers: "Single env", "SAL (MTA)" for sal at 50-50, High FK, High MW."""
    if col.arch == "single":
        return "Single env" + col.label[len("Single domain"):]
    if col.arch == "sal" and col.ratio == "50-50" and col.label.startswith("FK&MW(50/50)"):
        rest = col.label[len("FK&MW(50/50)"):]
        if show_alignment:  # the alignment is already in the label's suffix
            return "SAL" + rest
        return f"SAL ({alignment_short(col.alignment)})" + rest
    return col.label


def _columns(runs: Sequence[dict[str, Any]]) -> list[Column]:
    """Group runs into procedures, merge disjoint task sets, and give unique labels."""
    groups: dict[tuple[str, str, str, str], list[list[RunInfo]]] = {}
    by_procedure: dict[tuple, list[RunInfo]] = {}
    for r in runs:
        info = RunInfo(r["run_id"], int(r["seed"]), r["status"], tuple(r["tasks"]))
        key = (r["arch"], r["alignment"], r["ratio"], r["preset"], frozenset(info.tasks))
        by_procedure.setdefault(key, []).append(info)
    for (arch, alignment, ratio, preset, tasks), infos in by_procedure.items():
        # Same config, disjoint tasks (one single-domain baseline per domain): one column.
        slots = groups.setdefault((arch, alignment, ratio, preset), [])
        for slot in slots:
            if not tasks & {t for i in slot for t in i.tasks}:
                slot.extend(infos)
                break
        else:
            slots.append(list(infos))
    sal_alignments = {k[1] for k in groups if k[0] == "sal"}
    show = len(sal_alignments) > 1
    cols = [
        Column(procedure_label(a, al, ra, show_alignment=show), a, al, ra, pr, sorted(slot, key=lambda i: (i.seed, i.run_id)))
        for (a, al, ra, pr), slots in groups.items()
        for slot in slots
    ]
    # Labels that still collide: add what differs (alignment, ratio, preset), then the tasks.
    for _ in range(2):
        by_label: dict[str, list[Column]] = {}
        for c in cols:
            by_label.setdefault(c.label, []).append(c)
        for same in by_label.values():
            if len(same) < 2:
                continue
            differ = [f for f in ("alignment", "ratio", "preset") if len({getattr(c, f) for c in same}) > 1]
            for c in same:
                if differ:
                    c.label += " [" + ", ".join(str(getattr(c, f)) for f in differ) + "]"
                else:
                    c.label += " {" + ",".join(t.split("/", 1)[-1] for t in c.tasks) + "}"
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


def _split(value: str | None) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    return items or None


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

    empty = f"no runs in {db}; train some with salctl train"
    if "://" not in db and not Path(db).expanduser().exists():
        raise SalctlError(empty)  # never create a stray empty database just to report on it
    run_ids = _split(runs) if isinstance(runs, str) else (list(runs) if runs is not None else None)
    filters = {"arch": _split(arch), "alignment": _split(alignment), "ratio": _split(ratio)}
    with ResultsDB(db) as store:
        every = store.list_runs()
        if not every:
            raise SalctlError(empty)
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
    domain_rank = {"mw": 0, "fk": 1}
    ordered = sorted(tasks, key=lambda t: domain_rank.get(t.split("/", 1)[0], 2))
    return Selection(db=db, columns=_columns(details), frame=frame, tasks=ordered)


# -- the tables ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One table value: millions of samples (None: task not trained), n reached of N runs."""

    value: float | None
    seeds: int
    reached: int
    bold: bool = False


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
    """header -> (sum of values, tasks the column trained, tasks with a nonzero value)."""
    success: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    aggregates: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)


def _first_reach(frame: Any, threshold: float) -> dict[tuple[str, str], float]:
    """(run, task) -> samples_updated in millions at the first epoch with success >= threshold."""
    hit = frame[frame["success_rate"] >= threshold].sort_values("epoch")
    first = hit.groupby(["run_id", "task"], sort=False).first()
    return {k: float(v) / 1e6 for k, v in first["samples_updated"].items()}


def _threshold_table(
    name: str, title: str, tasks: list[str], cols: list[Column], headers: list[str],
    reach: dict[tuple[str, str], float],
) -> Table:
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
            cells[task, head] = Cell(value, len(runs), len(values))
            total += value
            trained += 1
            learned += value > 0
        totals[head] = (total, trained, learned)
    return Table(name, title, tasks, cols, headers, cells, totals)


def _mark_beats(table: Table, baseline: str) -> None:
    """Bold every value that beats the baseline column: nonzero and smaller than its value.
    A task the baseline never learned (0) is not marked, as in the paper's Table 1."""
    for task in table.tasks:
        base = table.cells[task, baseline].value
        for head in table.headers:
            cell = table.cells[task, head]
            if head != baseline and base and cell.value and cell.value < base:
                table.cells[task, head] = Cell(cell.value, cell.seeds, cell.reached, bold=True)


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
        for domain in ("mw", "fk", "all"):
            scores = [v for t, v in per_task.items() if domain == "all" or t.startswith(f"{domain}/")]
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


def build_tables(sel: Selection, threshold: float = 0.9) -> dict[str, Table]:
    """Tables 4 (Meta-World), 5 (Franka Kitchen), 1 (both, against the single-domain
    baseline) and the final-success table, each present only when it has rows and columns."""
    if not 0.0 < threshold <= 1.0:
        raise SalctlError(f"--threshold must be in (0, 1], not {threshold}")
    reach = _first_reach(sel.frame, threshold)
    pct = f"{threshold * 100:g}%"
    out: dict[str, Table] = {}
    for name, domain in (("table4", "mw"), ("table5", "fk")):
        tasks = sel.domain_tasks(domain)
        cols = [c for c in sel.columns if set(c.tasks) & set(tasks)]
        if tasks and cols:
            title = (
                f"Millions of {DOMAIN_NAMES[domain]} task samples consumed by gradient updates "
                f"up to the first evaluation with success >= {pct}: mean over the seeds that "
                f"reached it (n/N seeds); 0 where none did"
            )
            out[name] = _threshold_table(name, title, tasks, cols, [c.label for c in cols], reach)
    # Table 1: the single-domain baseline beside SAL with the manual alignment (paper Table 1).
    singles = [c for c in sel.columns if c.arch == "single"]
    sal = [c for c in sel.columns if c.arch == "sal" and c.alignment == "manual"]
    sal = sal or [c for c in sel.columns if c.arch == "sal"]
    cols = singles + sal
    if cols:
        show = len({c.alignment for c in sal}) > 1
        headers = [table1_label(c, show) for c in cols]
        title = (
            f"Millions of each task's samples consumed by gradient updates up to the first "
            f"evaluation with success >= {pct} (n/N seeds); bold: fewer than the "
            f"single-domain baseline"
        )
        table = _threshold_table("table1", title, list(sel.tasks), cols, headers, reach)
        if singles:
            _mark_beats(table, headers[0])
        out["table1"] = table
    out["success"] = _success_table(sel, threshold)
    return {k: out[k] for k in TABLES if k in out}


# -- rendering -------------------------------------------------------------------------------


def _millions(v: float | None) -> str:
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
        for agg in ("iqm:mw", "iqm:fk", "iqm:all"):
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
            text = _millions(c.value)
            if c.bold:
                text = f"{bold[0]}{text}{bold[1]}"
            row.append(text if c.value is None else f"{text} ({c.reached}/{c.seeds})")
        rows.append(row)
    rows.append(["total", *[_millions(table.totals[h][0]) for h in table.headers]])
    return rows


def _md(table: Table) -> str:
    rows = _display_rows(table, ("**", "**"))
    header = ["task", *table.headers]
    lines = [f"### {table.name}: {table.title}", ""]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * len(table.headers)) + "|")
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


_TEX_SPECIAL = {"&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$", "{": r"\{", "}": r"\}"}


def _tex(s: str) -> str:
    return "".join(_TEX_SPECIAL.get(ch, ch) for ch in s)


def _latex(table: Table) -> str:
    rows = _display_rows(table, ("\x00", "\x01"))

    def cell(s: str) -> str:
        return _tex(s).replace("\x00", r"\textbf{").replace("\x01", "}")

    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\small",
        f"\\caption{{{_tex(table.title)}.}}",
        f"\\label{{tab:{table.name}}}",
        r"\begin{tabular}{l" + "r" * len(table.headers) + "}",
        r"\toprule",
        " & ".join(["Task", *[_tex(h) for h in table.headers]]) + r" \\",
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
    """Machine-readable wide form: plain numbers, one value column and one n/N column each."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if table.name == "success":
        w.writerow(["task", *[f"{h} {k}" for h in table.headers for k in ("mean", "min", "max", "seeds")]])
        for task in table.tasks:
            row: list[Any] = [task]
            for h in table.headers:
                s = table.success.get((task, h))
                row += ["", "", "", ""] if s is None else [repr(s["mean"]), repr(s["min"]), repr(s["max"]), s["seeds"]]
            w.writerow(row)
        for agg in ("iqm:mw", "iqm:fk", "iqm:all"):
            if any((agg, h) in table.aggregates for h in table.headers):
                row = [agg]
                for h in table.headers:
                    a = table.aggregates.get((agg, h))
                    row += ["", "", "", ""] if a is None else [repr(a["value"]), repr(a["ci_low"]), repr(a["ci_high"]), a["seeds"]]
                w.writerow(row)
        return buf.getvalue()
    w.writerow(["task", *[x for h in table.headers for x in (h, f"{h} seeds")]])
    for task in table.tasks:
        row = [task]
        for h in table.headers:
            c = table.cells[task, h]
            row += ["", ""] if c.value is None else [repr(c.value), f"{c.reached}/{c.seeds}"]
        w.writerow(row)
    w.writerow(["total", *[x for h in table.headers for x in (repr(table.totals[h][0]), "")]])
    return buf.getvalue()


def long_form(table: Table) -> list[dict[str, Any]]:
    """The table as JSON-ready objects (module docstring)."""
    rows: list[dict[str, Any]] = []
    for col, head in zip(table.columns, table.headers, strict=True):
        base = {"table": table.name, "procedure": head, "arch": col.arch,
                "alignment": col.alignment, "ratio": col.ratio}
        if table.name == "success":
            for task in table.tasks:
                s = table.success.get((task, head))
                if s is not None:
                    rows.append({**base, "task": task, "seeds": s["seeds"],
                                 "seeds_reached": s["seeds_reached"], "value": s["mean"],
                                 "std": s["std"], "min": s["min"], "max": s["max"]})
            for agg in ("iqm:mw", "iqm:fk", "iqm:all"):
                a = table.aggregates.get((agg, head))
                if a is not None:
                    rows.append({**base, "task": agg, "seeds": a["seeds"], "seeds_reached": None,
                                 "value": a["value"], "ci_low": a["ci_low"],
                                 "ci_high": a["ci_high"], "tasks": a["tasks"]})
            continue
        for task in table.tasks:
            c = table.cells[task, head]
            rows.append({**base, "task": task, "seeds": c.seeds, "seeds_reached": c.reached,
                         "value": c.value})
        total, trained, learned = table.totals[head]
        rows.append({**base, "task": "total", "seeds": len(col.runs), "seeds_reached": None,
                     "value": total, "tasks": trained, "tasks_reached": learned})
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
