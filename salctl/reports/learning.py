"""Which tasks a procedure learns, and how fast: one row per (procedure, task).

The report of a learning study (the kitchen study, `salctl.studies`): for each procedure and
task, the seeds that reached the threshold, and over those seeds the env steps of the task and
the samples of it consumed by gradient updates up to the first evaluation at the threshold (the
paper's measure, appendix D's C x GS x BS counted), each seed's best evaluation success, and the
best rate of each of the domain's diagnostics (`salctl.envs.Domain.diagnostics`, for the
kitchen its own laxer completion rule) with the epoch it came at: how close a learner came
where it did not succeed. The paper's single-domain value (Tables 4 and 5) stands beside each
task. A seed that never reached the threshold counts as "not reached", never as zero steps.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LearningRow", "figures", "learning_rows", "render_md", "write"]


@dataclass(frozen=True)
class LearningRow:
    procedure: str
    task: str
    seeds: list[int]
    reached: list[bool]
    """Per seed (in ``seeds`` order): reached the threshold at some evaluation."""
    env_steps: list[int | None]
    """Per seed: env steps of the task at its first evaluation at the threshold (None: never)."""
    samples: list[int | None]
    """Per seed: samples of the task consumed by updates up to then (None: never)."""
    best_success: list[float]
    final_success: list[float]
    final_return: list[float]
    last_env_steps: list[int]
    """Per seed: env steps of the task at its last evaluation so far."""
    diagnostics: dict[str, list[float]] = field(default_factory=dict)
    """Diagnostic name -> per seed, its best evaluation rate."""
    paper_single: float | None = None
    """The paper's single-domain millions (0: never learned there; None: not in its tables)."""

    @property
    def n_reached(self) -> int:
        return sum(self.reached)

    def mean_of_reached(self, values: list[int | None]) -> float | None:
        got = [v for v in values if v is not None]
        return float(np.mean(got)) if got else None


def _paper_single() -> dict[str, float]:
    from salctl.reports.study import paper_tables

    _, tables = paper_tables()
    return {r.task: r.values["single"] for t in tables.values() for r in t.rows}


def learning_rows(sel, threshold: float = 0.9) -> list[LearningRow]:
    """One `LearningRow` per (column, task) of the selection ``sel``
    (`salctl.reports.tables.select`), in column order, then task order."""
    from salctl.db import ResultsDB

    frame = sel.frame
    paper = _paper_single()
    rows = []
    with ResultsDB(sel.db, read_only=True) as store:
        stats = {r.run_id: store.run_epochs(r.run_id) for c in sel.columns for r in c.runs}
    for col in sel.columns:
        for task in col.tasks:
            runs = col.runs_with(task)
            row: dict[str, Any] = {k: [] for k in (
                "seeds", "reached", "env_steps", "samples", "best_success", "final_success",
                "final_return", "last_env_steps")}
            diags: dict[str, dict[int, float]] = {}
            for r in runs:
                f = frame[(frame["run_id"] == r.run_id) & (frame["task"] == task)]
                f = f.sort_values("epoch")
                if f.empty:
                    continue
                hit = f[f["success_rate"] >= threshold]
                row["seeds"].append(r.seed)
                row["reached"].append(not hit.empty)
                row["env_steps"].append(None if hit.empty else int(hit["task_env_steps"].iloc[0]))
                row["samples"].append(None if hit.empty else int(hit["samples_updated"].iloc[0]))
                row["best_success"].append(float(f["success_rate"].max()))
                row["final_success"].append(float(f["success_rate"].iloc[-1]))
                row["final_return"].append(float(f["mean_return"].iloc[-1]))
                row["last_env_steps"].append(int(f["task_env_steps"].iloc[-1]))
                # Diagnostics are stored per epoch as NAME@TASK (salctl.evaluation).
                for e in stats[r.run_id]:
                    for name, value in e["stats"].items():
                        base, _, key = name.partition("@")
                        if key == task and np.isfinite(value):
                            best = diags.setdefault(base, {})
                            best[r.seed] = max(best.get(r.seed, 0.0), float(value))
            if row["seeds"]:
                per_seed = {n: [v.get(s, float("nan")) for s in row["seeds"]]
                            for n, v in diags.items()}
                rows.append(LearningRow(col.label, task, **row, diagnostics=per_seed,
                                        paper_single=paper.get(task)))
    return rows


def _m(x: float | None, scale: float, digits: int) -> str:
    return "–" if x is None else f"{x / scale:.{digits}f}"


def render_md(rows: list[LearningRow], threshold: float = 0.9) -> str:
    """The rows as a Markdown table: seeds at the threshold, env steps (thousands) and samples
    (millions) to it over the seeds that reached it, best and final success per seed."""
    pct = f"{threshold:.0%}"
    diag_names = sorted({n for r in rows for n in r.diagnostics})
    head = ["procedure", "task", f"seeds at {pct}", f"env steps to {pct}, k",
            f"samples to {pct}, M", "paper single, M", "best success per seed",
            "final return per seed", "env steps so far, k",
            *[f"best {n} per seed" for n in diag_names]]
    out = [f"Each task's first evaluation at {pct} success: the mean over the seeds that reached "
           "it (– where none did), with each seed's value in brackets.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        steps = " ".join("–" if v is None else f"{v / 1e3:.0f}" for v in r.env_steps)
        samples = " ".join("–" if v is None else f"{v / 1e6:.1f}" for v in r.samples)
        paper = "–" if r.paper_single is None else (
            "not learned" if r.paper_single == 0 else f"{r.paper_single:.1f}")
        cells = [
            r.procedure, r.task, f"{r.n_reached}/{len(r.seeds)}",
            f"{_m(r.mean_of_reached(r.env_steps), 1e3, 0)} [{steps}]",
            f"{_m(r.mean_of_reached(r.samples), 1e6, 1)} [{samples}]", paper,
            " ".join(f"{v:.1f}" for v in r.best_success),
            " ".join(f"{v:.0f}" for v in r.final_return),
            " ".join(f"{v / 1e3:.0f}" for v in r.last_env_steps),
            *[" ".join(f"{v:.1f}" for v in r.diagnostics.get(n, [])) or "–" for n in diag_names],
        ]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def write(rows: list[LearningRow], out: Path, threshold: float = 0.9) -> list[Path]:
    """``learning.md`` and ``learning.json`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "learning.md", out / "learning.json"
    md.write_text(render_md(rows, threshold))
    js.write_text(json.dumps({"threshold": threshold, "rows": [asdict(r) for r in rows]},
                             indent=2) + "\n")
    return [md, js]


def _versions(config: dict[str, Any]) -> dict[str, str]:
    """A procedure's reward versions (a configuration stored before they existed: each
    domain's first)."""
    from salctl.envs.registry import first_reward_versions

    return config.get("reward_versions") or first_reward_versions()


def _rank(domain: str, version: str) -> int:
    """`salctl.envs.registry.Domain.version_rank` of a stored domain name (-1 when the domain
    is not installed)."""
    from salctl.envs.registry import DOMAINS

    return DOMAINS[domain].version_rank(version) if domain in DOMAINS else -1


def figures(sel, out: Path, band: str = "range") -> list[Path]:
    """The learning study's figures under ``out``: ``tasks`` (success above return per task,
    over seeds) of the procedures on each domain's current reward version (of every procedure
    when none is), and ``versions-TASK`` for each task trained on more than one version: every
    procedure of that task, the old rewards beside the new."""
    from salctl.envs.registry import current_reward_versions
    from salctl.reports.curves import plot_task_grid
    from salctl.reports.selection import subset

    now = current_reward_versions()
    current = subset(sel, lambda c: _versions(c.config) == now)
    paths = plot_task_grid(current if current.columns else sel, out, band)
    for task in sel.tasks:
        cols = [c for c in sel.columns if task in c.tasks]
        if len({json.dumps(_versions(c.config), sort_keys=True) for c in cols}) > 1:
            name = f"versions-{task.split('/', 1)[1]}"
            one = subset(sel, lambda c: True, [task])
            # Newest version first: it takes the first (boldest) style of the figure.
            one.columns.sort(key=lambda c: [-_rank(d, v)
                                            for d, v in sorted(_versions(c.config).items())])
            paths += plot_task_grid(one, out, band, name)
    return paths
