"""Success curves: mean success over tasks against env steps per task (paper Figures 2, 3, 6).

One line per procedure (the columns of `salctl.reports.tables`), one figure per domain and one
for both domains' tasks together, each as PNG and PDF at paper column width. The x axis is the
training env steps taken in each task (the ``task_env_steps`` counter, averaged over the tasks
and seeds of the procedure at each epoch), so procedures trained on different numbers of tasks
share a scale. A seed's curve is its mean success over the figure's tasks at each evaluation;
the line is the mean over seeds, the band either the min-max over seeds (``range``, as the
paper) or the 95% stratified-bootstrap interval of the mean over (run, task) scores (``ci``).
`plot_task_grid` draws every task on its own, success above return, in one figure.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.reports.tables import Column, Selection

__all__ = ["BANDS", "METRICS", "Curve", "curves", "plot_curves", "plot_task_grid", "task_grid"]

BANDS = ("range", "ci")
METRICS = {"success_rate": ("curves", "mean success rate"), "mean_return": ("returns", "mean return")}
"""Plotted column of the task rows -> (file name prefix, y axis label): success curves, and the
return curves that show learning before any success."""
FIG_SIZE_IN = (3.3, 2.4)
"""One column of a two-column paper."""
FONT_PT = 8
LEGEND_WIDTH = 40
"""Characters per legend line: a label longer than this wraps."""
CI_REPS = 1000
STYLE = {
    "font.size": FONT_PT, "axes.titlesize": FONT_PT, "axes.labelsize": FONT_PT,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "legend.fontsize": 7,
    "legend.title_fontsize": 7, "pdf.fonttype": 42,
}  # fmt: skip


@dataclass(frozen=True)
class Curve:
    """One procedure's line: per evaluation epoch, x (env steps per task), mean and band."""

    label: str
    epochs: np.ndarray
    env_steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _curve(sel: Selection, col: Column, tasks: list[str], band: str,
           metric: str = "success_rate") -> Curve | None:
    from salctl.reports.stats import mean, stratified_bootstrap

    ids = {r.run_id: r.seed for r in col.runs}
    f = sel.frame
    f = f[f["run_id"].isin(list(ids)) & f["task"].isin(tasks)]
    if f.empty:
        return None
    # Runs merged in one column (one per domain) are one seed: group by the seed value. A
    # seed's point at an epoch needs every task it trains: while one domain's run is ahead of
    # the other's, its later epochs would otherwise stand for all the tasks.
    per_seed = f.groupby(["seed", "epoch"]).agg(
        success=(metric, "mean"), steps=("task_env_steps", "mean"), n=("task", "nunique")
    )
    trained = f.groupby("seed")["task"].nunique()
    whole = per_seed["n"].to_numpy() == trained.reindex(per_seed.index.get_level_values("seed")).to_numpy()
    per_seed = per_seed[whole]
    if per_seed.empty:
        return None
    keep = set(per_seed.index)
    f = f[[k in keep for k in zip(f["seed"], f["epoch"], strict=True)]]
    by_epoch = per_seed.groupby(level="epoch")
    epochs = np.array(sorted(f["epoch"].unique()))
    mu = by_epoch["success"].mean().reindex(epochs).to_numpy()
    steps = by_epoch["steps"].mean().reindex(epochs).to_numpy()
    if band == "range":
        low = by_epoch["success"].min().reindex(epochs).to_numpy()
        high = by_epoch["success"].max().reindex(epochs).to_numpy()
    else:
        low, high = np.empty_like(mu), np.empty_like(mu)
        for i, (_, at) in enumerate(f.groupby("epoch", sort=True)):
            per_task = [g[metric].to_numpy() for _, g in at.groupby("task")]
            ci = stratified_bootstrap(per_task, mean, reps=CI_REPS, seed=i)
            low[i], high[i] = ci.low, ci.high
    return Curve(col.label, epochs, steps, mu, low, high)


def curves(sel: Selection, tasks: list[str], band: str = "range",
           metric: str = "success_rate") -> list[Curve]:
    """One `Curve` per procedure that trained any of ``tasks``, of ``metric`` (`METRICS`)."""
    if band not in BANDS:
        raise SalctlError(f"unknown band {band!r}; valid bands: {', '.join(BANDS)}")
    if metric not in METRICS:
        raise SalctlError(f"unknown metric {metric!r}; valid metrics: {', '.join(METRICS)}")
    out = [_curve(sel, c, tasks, band, metric) for c in sel.columns]
    return [c for c in out if c is not None]


def _steps_label(x: float, _pos: int) -> str:
    """Tick label of an env-step count: 1500 -> 1.5k, 2000000 -> 2M."""
    for scale, unit in ((1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:g}{unit}"
    return f"{x:g}"


def shared_settings(labels: list[str]) -> tuple[list[str], str]:
    """Column labels without the settings every one of them has (a label's ``, ``-separated
    parts after its name), and those settings joined ("" if none)."""
    parts = [label.split(", ") for label in labels]
    common = set.intersection(*(set(p[1:]) for p in parts)) if len(parts) > 1 else set()
    names = [", ".join(q for j, q in enumerate(p) if j == 0 or q not in common) for p in parts]
    shared = ", ".join(q for q in parts[0][1:] if q in common) if parts else ""
    return names, shared


def legend_labels(labels: list[str]) -> tuple[list[str], str]:
    """Column labels as a legend at column width shows them: `shared_settings` said once, and
    each label wrapped to `LEGEND_WIDTH` characters. Returns the labels and the shared
    settings ("" if none)."""
    names, shared = shared_settings(labels)
    return [textwrap.fill(n, LEGEND_WIDTH) for n in names], shared


def _draw(ax, lines: list[Curve], names: list[str], colors: list[str], metric: str) -> None:
    """The lines of one panel, each with its band, on the axes ``ax``."""
    import matplotlib.ticker

    for c, name, color in zip(lines, names, colors, strict=True):
        ax.plot(c.env_steps, c.mean, color=color, lw=1.2, marker="o" if len(c.epochs) < 3 else None,
                ms=3, label=name)
        ax.fill_between(c.env_steps, c.low, c.high, color=color, alpha=0.2, lw=0)
    if metric == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_steps_label))
    ax.grid(alpha=0.3, lw=0.5)


def _legend_title(band: str, shared: str, wrap: bool = True) -> str:
    """What the band shows and the settings every line shares, on lines of `LEGEND_WIDTH`
    (``wrap``) or on one line."""
    shade = "min-max over seeds" if band == "range" else "95% bootstrap CI"
    if not shared:
        return f"shaded: {shade}"
    return f"shaded: {shade}\nall: {textwrap.fill(shared, LEGEND_WIDTH)}" if wrap else f"shaded: {shade}; all: {shared}"


def _figure(lines: list[Curve], title: str, band: str, metric: str = "success_rate"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=FIG_SIZE_IN)
    names, shared = legend_labels([c.label for c in lines])
    _draw(ax, lines, names, [f"C{i % 10}" for i in range(len(lines))], metric)
    ax.set_xlabel("env steps per task")
    ax.set_ylabel(METRICS[metric][1])
    ax.set_title(title)
    ax.legend(title=_legend_title(band, shared), loc="best", frameon=False)
    fig.tight_layout()
    return fig


PANEL_IN = (2.2, 1.8)
"""One panel of the per-task grid."""


def task_grid(sel: Selection, band: str = "range"):
    """The per-task figure: one column per task of the runs, the success curve above the return
    curve, one line per procedure that trained the task; a procedure keeps its color in every
    panel, so that a claim about one task reads off its own column."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    tasks = list(sel.tasks)
    if not tasks:
        raise SalctlError("no task rows among the selected runs: nothing to draw")
    labels = [c.label for c in sel.columns]
    names, shared = legend_labels(labels)
    color = {label: f"C{i % 10}" for i, label in enumerate(labels)}
    name = dict(zip(labels, names, strict=True))
    # The legend below the panels, one column per panel's width (a label of `LEGEND_WIDTH`
    # characters at 7 pt takes about one), as many rows as that needs.
    ncol = max(1, min(len(labels), len(tasks)))
    legend_in = 0.3 + 0.15 * -(-len(labels) // ncol)
    height = PANEL_IN[1] * len(METRICS) + legend_in
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(METRICS), len(tasks), squeeze=False, sharex="col",
                                 figsize=(PANEL_IN[0] * len(tasks), height))
        for j, task in enumerate(tasks):
            for i, metric in enumerate(METRICS):
                lines = curves(sel, [task], band, metric)
                ax = axes[i][j]
                _draw(ax, lines, [name[c.label] for c in lines], [color[c.label] for c in lines], metric)
                if i == 0:
                    ax.set_title(task)
                if i == len(METRICS) - 1:
                    ax.set_xlabel("env steps per task")
                if j == 0:
                    ax.set_ylabel(METRICS[metric][1])
        handles = [Line2D([], [], color=color[lb], lw=1.2) for lb in labels]
        title = _legend_title(band, shared, wrap=len(tasks) < 3)
        fig.legend(handles, names, title=title, loc="lower center", ncol=ncol, frameon=False)
        fig.tight_layout(rect=(0, (legend_in + 0.15 * title.count("\n")) / height, 1, 1))
    return fig


def _save(fig, stem: Path, dpi: int) -> list[Path]:
    """``fig`` as ``stem.png`` and ``stem.pdf``, then closed; returns the two paths."""
    import matplotlib.pyplot as plt

    paths = [stem.with_name(f"{stem.name}.{suffix}") for suffix in ("png", "pdf")]
    for path in paths:
        fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return paths


def plot_task_grid(sel: Selection, out: Path, band: str = "range") -> list[Path]:
    """Write `task_grid` as ``tasks.png`` and ``.pdf`` under ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    return _save(task_grid(sel, band), out / "tasks", dpi=200)


def plot_curves(sel: Selection, out: Path, band: str = "range",
                metric: str = "success_rate") -> list[Path]:
    """Write ``curves_<domain>.png`` and ``.pdf`` under ``out`` for each domain the runs
    trained (``curves_mw``, ``curves_fk``, ...) and ``curves_all`` when they span several;
    returns the paths written. ``metric="mean_return"`` draws the return curves instead, as
    ``returns_<domain>``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    figures = [(d.name, sel.domain_tasks(d.name), d.label) for d in DOMAINS.values()
               if sel.domain_tasks(d.name)]
    if len(figures) > 1:
        figures.append(("all", list(sel.tasks), " + ".join(title for _, _, title in figures)))
    paths: list[Path] = []
    with plt.rc_context(STYLE):
        for name, tasks, title in figures:
            lines = curves(sel, tasks, band, metric)
            count = f"{len(tasks)} task{'s' if len(tasks) != 1 else ''}"
            fig = _figure(lines, f"{title} ({count})", band, metric)
            paths += _save(fig, out / f"{METRICS[metric][0]}_{name}", dpi=300)
    return paths
