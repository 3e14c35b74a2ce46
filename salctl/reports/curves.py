"""Success curves: mean success over tasks against env steps per task (paper Figures 2, 3, 6).

One line per procedure (the columns of `salctl.reports.tables`), one figure per domain and one
for both domains' tasks together, each as PNG and PDF at paper column width. The x axis is the
training env steps taken in each task (the ``task_env_steps`` counter, averaged over the tasks
and seeds of the procedure at each epoch), so procedures trained on different numbers of tasks
share a scale. A seed's curve is its mean success over the figure's tasks at each evaluation;
the line is the mean over seeds, the band either the min-max over seeds (``range``, as the
paper) or the 95% stratified-bootstrap interval of the mean over (run, task) scores (``ci``).
Returns are not averaged across domains, whose scales differ: the all-domain return figure
has one panel per domain. `plot_task_grid` draws every task on its own, success above return,
in one figure.

Every figure is read without the data hiding: each procedure keeps one colour, dash pattern
and hollow marker (at each evaluation) in every panel and figure, lines drawn later are
thinner, so lines that coincide (at zero success, say) all show; no value is moved. The
legend, whose entries say how many seeds each line averages ("n = 3 seeds"), and the caption
(what the band shows, the settings every procedure shares) stand below the axes, never on them.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.reports.names import shared_settings
from salctl.reports.tables import Column, Selection

__all__ = ["BANDS", "METRICS", "Curve", "curve_figures", "curves", "plot_curves", "plot_task_grid",
           "task_grid"]

BANDS = ("range", "ci")
METRICS = {"success_rate": ("curves", "mean success rate"), "mean_return": ("returns", "mean return")}
"""Plotted column of the task rows -> (file name prefix, y axis label): success curves, and the
return curves that show learning before any success."""
FIG_SIZE_IN = (3.3, 2.4)
"""One column of a two-column paper: its width, and the height of a one-panel figure's axes
with their title and labels (the legend and the caption come below)."""
DOMAIN_PANEL_IN = 1.9
"""Height of each domain's panel in the figure of returns per domain."""
CAPTION_PT = 6.5
PAD_IN = 0.06
LINESTYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")
"""A procedure's dash pattern and marker: (i % 4, i % 7) gives 28 distinct pairs."""
MAX_MARKERS = 12
"""Marks per line at most: a longer curve marks every k-th evaluation, each line from another
start, so that marks of coinciding lines fall apart."""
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
    seeds: np.ndarray
    """Per epoch, the number of seeds the mean is over."""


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
    seeds = by_epoch["success"].count().reindex(epochs).to_numpy()
    if band == "range":
        low = by_epoch["success"].min().reindex(epochs).to_numpy()
        high = by_epoch["success"].max().reindex(epochs).to_numpy()
    else:
        low, high = np.empty_like(mu), np.empty_like(mu)
        for i, (_, at) in enumerate(f.groupby("epoch", sort=True)):
            per_task = [g[metric].to_numpy() for _, g in at.groupby("task")]
            ci = stratified_bootstrap(per_task, mean, reps=CI_REPS, seed=i)
            low[i], high[i] = ci.low, ci.high
    return Curve(col.label, epochs, steps, mu, low, high, seeds)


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


def legend_labels(labels: list[str]) -> tuple[list[str], str]:
    """Column labels as a legend at column width shows them: `shared_settings` said once, and
    each label wrapped to `LEGEND_WIDTH` characters. Returns the labels and the shared
    settings ("" if none)."""
    names, shared = shared_settings(labels)
    return [textwrap.fill(n, LEGEND_WIDTH) for n in names], shared


def seeds_text(counts) -> str:
    """"n = 3 seeds" for a line whose every point averages 3 seeds, "n = 2–3 seeds" where
    points average different numbers of seeds."""
    lo, hi = int(min(counts)), int(max(counts))
    if lo == hi:
        return f"n = {hi} seed{'s' if hi != 1 else ''}"
    return f"n = {lo}–{hi} seeds"


def _entry(name: str, n: str) -> str:
    """A legend entry: the (wrapped) name, then its seed count, on the name's last line where
    it fits in `LEGEND_WIDTH` characters, else on a line of its own (never broken)."""
    lines = name.split("\n")
    if len(lines[-1]) + len(n) + 2 <= LEGEND_WIDTH:
        lines[-1] = f"{lines[-1]}, {n}"
    else:
        lines.append(n)
    return "\n".join(lines)


def _styles(sel: Selection) -> dict[str, dict]:
    """Column label -> its line style in every panel and figure: colour, dash pattern and hollow
    marker by column index (`LINESTYLES`, `MARKERS`), each later column thinner (drawn on top),
    so that a line coinciding with an earlier one leaves it showing at both edges and between
    its dashes."""
    out = {}
    for i, col in enumerate(sel.columns):
        k = min(i, 3)
        out[col.label] = {"color": f"C{i % 10}", "ls": LINESTYLES[i % len(LINESTYLES)],
                          "marker": MARKERS[i % len(MARKERS)], "lw": 1.8 - 0.3 * k,
                          "ms": 4.5 - 0.5 * k, "mfc": "none", "mew": 0.8}
    return out


def _draw(ax, lines: list[Curve], styles: dict[str, dict], names: dict[str, str], metric: str) -> None:
    """The lines of one panel, each with its band, on the axes ``ax``; each line's label is its
    name and the seeds it averages in this panel."""
    import matplotlib.ticker

    order = list(styles)
    for c in lines:
        style = styles[c.label]
        # Every evaluation marked, or every k-th one, from a start of the line's own.
        step = -(-len(c.epochs) // MAX_MARKERS)
        ax.plot(c.env_steps, c.mean, markevery=(order.index(c.label) % step, step),
                label=f"{names[c.label]}, {seeds_text(c.seeds)}", **style)
        ax.fill_between(c.env_steps, c.low, c.high, color=style["color"], alpha=0.2, lw=0)
    if metric == "success_rate":
        ax.set_ylim(-0.05, 1.05)  # a marker at 0 or 1 is drawn whole
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_steps_label))
    ax.grid(alpha=0.3, lw=0.5)


def held_note(sel: Selection, tasks: list[str]) -> list[str]:
    """The caption's note on the runs of ``tasks`` that stopped early once every task held its
    threshold (``train.stop_after_held``): the points after a run's stop average the others."""
    runs = [r for c in sel.columns for r in c.runs if set(r.tasks) & set(tasks)]
    held = sum(r.held for r in runs)
    if not held:
        return []
    return [f"{held} of {len(runs)} runs stopped before their last epoch, once every task had "
            "held the threshold for train.stop_after_held evaluations in a row; after a run's "
            "stop its procedure's line and band are over the seeds still training."]


def _caption(band: str, shared: str, varies: bool, notes: list[str] = ()) -> list[str]:
    """The caption's paragraphs: what the lines and the band show, where seed counts differ,
    and the settings every procedure shares."""
    shade = ("min-max over seeds" if band == "range"
             else "95% stratified-bootstrap CI of the mean over (run, task) scores")
    first = (f"Lines: mean over the n seeds of the legend, marked at evaluations; shaded: {shade}. "
             "Lines that coincide are drawn thinner on top; no value is offset.")
    if varies:
        first += (" Where n is a range, not every point averages as many seeds (a seed counts "
                  "at an evaluation it finished in every task of the panel).")
    out = [first, *notes]
    if shared:
        out.append(f"All: {shared}.")
    return out


def _below(fig, handles: list, labels: list[str], caption: list[str], top_in: float) -> None:
    """The legend (framed, in as many columns as the figure's width takes) and the caption
    below the axes, never on them: the figure grows by their height while its axes, titles and
    labels keep ``top_in`` inches."""
    renderer = fig.canvas.get_renderer()
    width_in, dpi = fig.get_figwidth(), fig.dpi
    room = (width_in - 2 * PAD_IN) * dpi
    legend = None
    for ncol in range(len(labels), 0, -1):
        if legend is not None:
            legend.remove()
        legend = fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=True,
                            fancybox=False, edgecolor="0.6", framealpha=1.0, handlelength=3.2)
        if legend.get_window_extent(renderer).width <= room:
            break
    text = fig.text(0.5, 0.0, "", ha="center", va="bottom", fontsize=CAPTION_PT,
                    multialignment="left")
    chars = int(width_in * 72 / (0.5 * CAPTION_PT))
    while True:
        text.set_text("\n".join(textwrap.fill(p, chars) for p in caption))
        if text.get_window_extent(renderer).width <= room or chars <= 20:
            break
        chars -= 3
    legend_in = legend.get_window_extent(renderer).height / dpi
    caption_in = text.get_window_extent(renderer).height / dpi
    below = 3 * PAD_IN + legend_in + caption_in
    height = top_in + below
    fig.set_size_inches(width_in, height)
    text.set_y(PAD_IN / height)
    legend.set_bbox_to_anchor((0.5, (2 * PAD_IN + caption_in) / height), transform=fig.transFigure)
    fig.tight_layout(rect=(0, below / height, 1, 1))


def _legend(sel: Selection, styles: dict[str, dict], names: dict[str, str],
            counts: dict[str, list[int]]) -> tuple[list, list[str]]:
    """Handles and entries of the procedures drawn (``counts``: label -> the seed counts of
    its points), in column order, each entry with its seeds."""
    from matplotlib.lines import Line2D

    drawn = [c.label for c in sel.columns if c.label in counts]
    handles = [Line2D([], [], **styles[lb]) for lb in drawn]
    return handles, [_entry(names[lb], seeds_text(counts[lb])) for lb in drawn]


def _names(sel: Selection) -> tuple[dict[str, str], str]:
    """Column label -> its legend name (`legend_labels`), and the settings all share."""
    labels = [c.label for c in sel.columns]
    names, shared = legend_labels(labels)
    return dict(zip(labels, names, strict=True)), shared


def _panels(sel: Selection, panels: list[tuple[str, list[str]]], band: str, metric: str,
            title: str | None = None):
    """A column-width figure of one axes per (title, tasks) of ``panels``, stacked over a
    shared x axis, each the procedures' mean over its tasks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = _styles(sel)
    names, shared = _names(sel)
    top = FIG_SIZE_IN[1] if len(panels) == 1 else DOMAIN_PANEL_IN * len(panels) + 0.3
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(panels), 1, squeeze=False, sharex=True,
                                 figsize=(FIG_SIZE_IN[0], top))
        counts: dict[str, list[int]] = {}
        for ax, (panel, tasks) in zip(axes[:, 0], panels, strict=True):
            lines = curves(sel, tasks, band, metric)
            _draw(ax, lines, styles, names, metric)
            for c in lines:
                counts.setdefault(c.label, []).extend(int(n) for n in c.seeds)
            ax.set_title(panel)
            ax.set_ylabel(METRICS[metric][1])
        axes[-1, 0].set_xlabel("env steps per task")
        if title:
            fig.suptitle(textwrap.fill(title, LEGEND_WIDTH + 10), fontsize=FONT_PT)
        handles, entries = _legend(sel, styles, names, counts)
        varies = any(min(v) != max(v) for v in counts.values())
        _below(fig, handles, entries, _caption(band, shared, varies,
                                                   held_note(sel, [t for _, ts in panels for t in ts])), top)
    return fig


PANEL_IN = (2.2, 1.8)
"""One panel of the per-task grid."""


def task_grid(sel: Selection, band: str = "range"):
    """The per-task figure: one column per task of the runs, the success curve above the return
    curve, one line per procedure that trained the task; a procedure keeps its colour, dashes
    and marker in every panel, so that a claim about one task reads off its own column. Where a
    procedure's seeds differ from task to task, the caption gives each task's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(sel.tasks)
    if not tasks:
        raise SalctlError("no task rows among the selected runs: nothing to draw")
    styles = _styles(sel)
    names, shared = _names(sel)
    top = PANEL_IN[1] * len(METRICS)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(METRICS), len(tasks), squeeze=False, sharex="col",
                                 figsize=(PANEL_IN[0] * max(len(tasks), 2), top))
        counts: dict[str, list[int]] = {}
        per_task: dict[str, dict[str, list[int]]] = {}
        for j, task in enumerate(tasks):
            for i, metric in enumerate(METRICS):
                lines = curves(sel, [task], band, metric)
                ax = axes[i][j]
                _draw(ax, lines, styles, names, metric)
                if i == 0:
                    for c in lines:
                        counts.setdefault(c.label, []).extend(int(n) for n in c.seeds)
                        per_task.setdefault(c.label, {})[task] = [int(n) for n in c.seeds]
                    ax.set_title(task)
                if i == len(METRICS) - 1:
                    ax.set_xlabel("env steps per task")
                if j == 0:
                    ax.set_ylabel(METRICS[metric][1])
        notes = [f"{names[lb].replace(chr(10), ' ')}: "
                 + ", ".join(f"{seeds_text(n)} on {t}" for t, n in by_task.items()) + "."
                 for lb, by_task in per_task.items()
                 if len({seeds_text(n) for n in by_task.values()}) > 1]
        if notes:
            notes = ["Seeds differ per task: " + " ".join(notes)]
        notes += held_note(sel, tasks)
        handles, entries = _legend(sel, styles, names, counts)
        varies = any(min(v) != max(v) for v in counts.values())
        _below(fig, handles, entries, _caption(band, shared, varies, notes), top)
    return fig


def _save(fig, stem: Path, dpi: int) -> list[Path]:
    """``fig`` as ``stem.png`` and ``stem.pdf``, then closed; returns the two paths."""
    import matplotlib.pyplot as plt

    paths = [stem.with_name(f"{stem.name}.{suffix}") for suffix in ("png", "pdf")]
    with plt.rc_context(STYLE):  # pdf.fonttype is read when saving
        for path in paths:
            fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return paths


def plot_task_grid(sel: Selection, out: Path, band: str = "range", name: str = "tasks") -> list[Path]:
    """Write `task_grid` as ``NAME.png`` and ``.pdf`` under ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    return _save(task_grid(sel, band), out / name, dpi=200)


def curve_figures(sel: Selection, band: str = "range", metric: str = "success_rate") -> list[tuple[str, object]]:
    """(file stem, Figure) of each figure `plot_curves` writes: one per domain the runs
    trained (``curves_mw``, ...), then ``curves_all`` over every task when they span several
    domains. For returns (``metric="mean_return"``, ``returns_<domain>``) ``returns_all`` has
    one panel per domain instead: returns of different domains are on different scales, and a
    mean over them would be ruled by the domain of the largest."""
    if metric not in METRICS:
        raise SalctlError(f"unknown metric {metric!r}; valid metrics: {', '.join(METRICS)}")
    prefix = METRICS[metric][0]

    def count(tasks: list[str]) -> str:
        return f"{len(tasks)} task{'s' if len(tasks) != 1 else ''}"

    domains = [(d.name, d.label, sel.domain_tasks(d.name)) for d in DOMAINS.values()
               if sel.domain_tasks(d.name)]
    out = [(f"{prefix}_{name}", _panels(sel, [(f"{label} ({count(tasks)})", tasks)], band, metric))
           for name, label, tasks in domains]
    if len(domains) > 1:
        if metric == "success_rate":
            both = " + ".join(label for _, label, _ in domains)
            fig = _panels(sel, [(f"{both} ({count(list(sel.tasks))})", list(sel.tasks))], band, metric)
        else:
            fig = _panels(sel, [(f"{label} ({count(tasks)})", tasks) for _, label, tasks in domains],
                          band, metric, title=f"{METRICS[metric][1].capitalize()} per domain (scales differ: not averaged)")
        out.append((f"{prefix}_all", fig))
    return out


def plot_curves(sel: Selection, out: Path, band: str = "range",
                metric: str = "success_rate") -> list[Path]:
    """Write `curve_figures` as ``<stem>.png`` and ``.pdf`` under ``out`` (``curves_mw``,
    ``curves_fk``, ``curves_all``; ``returns_...`` for ``metric="mean_return"``); returns the
    paths written."""
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for stem, fig in curve_figures(sel, band, metric):
        paths += _save(fig, out / stem, dpi=300)
    return paths
