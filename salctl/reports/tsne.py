"""t-SNE of a run's latent spaces (paper section 4.6, Figure 7).

Training stores, at its first and last epoch, the translation-layer outputs (the shared trunk's
input) and the shared-trunk outputs of evaluation states of every task (``latents-EEEE.npz``,
recorded in the database as ``latents`` artifacts). `draw` embeds each of the four sets with
t-SNE and draws them as a 2 x 2 figure. What the figure asks is whether tasks that share a task
ID (the alignment's shared ID) share latents: points are coloured by shared ID, so the tasks of
one ID in different domains have one colour, and shaped by domain (the registry's marker:
circles Meta-World, triangles the kitchen). The legends, beside the panels, give each ID's tasks
and how many states per task every panel embeds.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from salctl.errors import SalctlError


@dataclass(frozen=True)
class TsneParams:
    """What the embedding used; written on the figure and beside it."""

    perplexity: float = 30.0
    seed: int = 0
    max_iter: int = 1000
    init: str = "pca"


def latent_snapshots(db, run_id: str) -> list[tuple[int, Path]]:
    """(epoch, path) of the run's stored latents, oldest first; a clear error when there are none."""
    arts = sorted((a["epoch"], Path(a["path"])) for a in db.artifacts(run_id, kind="latents"))
    if not arts:
        raise SalctlError(
            f"run {run_id} has no stored latents; `salctl train` stores them at the first and the "
            "last epoch of every run (train a new run, or `salctl train --resume` an unfinished one)"
        )
    missing = [str(p) for _, p in arts if not p.exists()]
    if missing:
        raise SalctlError(f"run {run_id}: latent file {missing[0]} is missing on disk")
    return arts


def embed(x: np.ndarray, params: TsneParams, threads: int | None = None) -> np.ndarray:
    """``[n, d]`` -> ``[n, 2]`` with scikit-learn's t-SNE; perplexity must be below ``n``.
    Its OpenMP and BLAS pools take ``threads`` (default: `salctl.threads.pick`, the free
    cores)."""
    from sklearn.manifold import TSNE

    from salctl.threads import limited, pick

    if params.perplexity >= len(x):
        raise SalctlError(
            f"perplexity {params.perplexity:g} needs more than {len(x)} points; pass a smaller --perplexity"
        )
    n = pick() if threads is None else threads
    with limited(n):
        return TSNE(
            n_components=2, perplexity=params.perplexity, max_iter=params.max_iter,
            init=params.init, random_state=params.seed, n_jobs=n,
        ).fit_transform(np.asarray(x, np.float64))


def id_colours(ids: list[int]) -> dict[int, tuple]:
    """Shared task ID -> RGBA colour, one per ID (-1, a task without an ID: grey)."""
    import matplotlib

    groups = sorted({g for g in ids if g != -1})
    cmap = matplotlib.colormaps["tab20" if len(groups) > 10 else "tab10"]
    out = {g: tuple(float(v) for v in cmap(i % cmap.N)) for i, g in enumerate(groups)}
    out[-1] = (0.5, 0.5, 0.5, 1.0)
    return out


def _states(counts: dict[str, set[int]]) -> str:
    """How many states each panel embeds per task: "n = 64 states per task" where every task
    has as many in every panel, else each task's."""
    every = set().union(*counts.values()) if counts else set()
    if len(every) == 1:
        return f"n = {every.pop()} states per task"
    return "n per task: " + ", ".join(
        f"{t} {'/'.join(str(n) for n in sorted(v))}" for t, v in counts.items())


def figure(run: dict, data: dict[int, Any], params: TsneParams, threads: int | None = None):
    """The 2 x 2 figure of the run ``run`` (`ResultsDB.get_run`) from ``data``: epoch -> its
    latents (``translation``, ``trunk``, ``task``, ``domain``), the first and the last epoch;
    each embedding with ``threads`` (`embed`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from salctl.envs.registry import DOMAINS

    (first_epoch, last_epoch) = min(data), max(data)
    ids = {str(t): int(g) for t, g in run["alignment_ids"].items()}
    tasks = [str(t) for t in run["tasks"]]
    colours = id_colours([ids.get(t, -1) for t in tasks])

    fig, axes = plt.subplots(2, 2, figsize=(7.0, 6.4), layout="constrained")
    panels = [
        ("translation", first_epoch, "(a) translation layers"),
        ("translation", last_epoch, "(b) translation layers"),
        ("trunk", first_epoch, "(c) SAL policy (shared trunk)"),
        ("trunk", last_epoch, "(d) SAL policy (shared trunk)"),
    ]
    counts: dict[str, set[int]] = {}
    domains: dict[str, str] = {}
    for ax, (kind, epoch, title) in zip(axes.flat, panels, strict=True):
        z = data[epoch]
        xy = embed(z[kind], params, threads)
        labels, doms = np.asarray(z["task"]).astype(str), np.asarray(z["domain"]).astype(str)
        for t in tasks:
            m = labels == t
            if m.any():
                dom = domains.setdefault(t, str(doms[m][0]))
                counts.setdefault(t, set()).add(int(m.sum()))
                ax.scatter(xy[m, 0], xy[m, 1], s=9, color=colours[ids.get(t, -1)],
                           marker=_marker(dom), linewidths=0, alpha=0.8, label=t)
        ax.set_title(f"{title}, epoch {epoch}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    # Colour: one entry per shared ID with its tasks; marker: one per domain.
    by_id: dict[int, list[str]] = {}
    for t in tasks:
        if t in domains:
            by_id.setdefault(ids.get(t, -1), []).append(t)
    order = sorted(by_id, key=lambda g: (g == -1, g))
    fig.legend(
        [Line2D([], [], ls="", marker="s", ms=6, color=colours[g]) for g in order],
        [("no ID: " if g == -1 else f"ID {g}: ") + "\n  ".join(by_id[g]) for g in order],
        loc="outside right upper", fontsize=6, title=f"colour: shared task ID\n{_states(counts)}",
        title_fontsize=7, frameon=True,
    )
    present = list(dict.fromkeys(domains[t] for t in tasks if t in domains))
    fig.legend(
        [Line2D([], [], ls="", marker=_marker(d), ms=5, color="0.35") for d in present],
        [DOMAINS[d].label if d in DOMAINS else d for d in present],
        loc="outside right lower", fontsize=6, title="marker: domain", title_fontsize=7,
        frameon=True,
    )
    fig.suptitle(
        f"t-SNE of run {run['run_id']} ({run['arch']}, {run['alignment']}, {run['ratio']}, "
        f"seed {run['seed']}), epochs {first_epoch} and {last_epoch}\n"
        f"perplexity {params.perplexity:g}, seed {params.seed}, {params.max_iter} iterations, "
        f"init {params.init}",
        fontsize=7, x=0.01, ha="left", multialignment="left",  # clear of the legends at right
    )
    return fig


def draw(db, run_id: str, out_dir: Path, params: TsneParams) -> list[Path]:
    """Write ``tsne-RUN_ID.png``, ``.pdf`` and ``.json`` (the parameters, and the threads the
    embeddings took: `salctl.threads`) into ``out_dir``."""
    import matplotlib.pyplot as plt

    from salctl.threads import pick

    run = db.get_run(run_id)
    snaps = latent_snapshots(db, run_id)
    (first_epoch, first), (last_epoch, last) = snaps[0], snaps[-1]
    threads = pick()
    fig = figure({**run, "run_id": run_id}, {first_epoch: np.load(first), last_epoch: np.load(last)},
                 params, threads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"tsne-{run_id}.png", out_dir / f"tsne-{run_id}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=200)
    plt.close(fig)
    meta = out_dir / f"tsne-{run_id}.json"
    meta.write_text(json.dumps({
        "run_id": run_id, "epochs": [first_epoch, last_epoch], "tsne": asdict(params),
        "latents": [str(first), str(last)], "threads": threads,
    }, indent=2))
    return [*paths, meta]


def _marker(domain: str) -> str:
    """The registry's marker of ``domain`` (a square for a domain no longer registered)."""
    from salctl.envs.registry import DOMAINS

    d = DOMAINS.get(domain)
    return d.marker if d is not None else "s"
