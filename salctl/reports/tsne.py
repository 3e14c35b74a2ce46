"""t-SNE of a run's latent spaces (paper section 4.6, Figure 7).

Training stores, at its first and last epoch, the translation-layer outputs (the shared trunk's
input) and the shared-trunk outputs of evaluation states of every task (``latents-EEEE.npz``,
recorded in the database as ``latents`` artifacts). `draw` embeds each of the four sets with
t-SNE and draws them as a 2 x 2 figure: points coloured by task and shaped by domain; tasks that
share an alignment ID share a hue and stand together in the legend.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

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


def embed(x: np.ndarray, params: TsneParams) -> np.ndarray:
    """``[n, d]`` -> ``[n, 2]`` with scikit-learn's t-SNE; perplexity must be below ``n``."""
    from sklearn.manifold import TSNE

    if params.perplexity >= len(x):
        raise SalctlError(
            f"perplexity {params.perplexity:g} needs more than {len(x)} points; pass a smaller --perplexity"
        )
    return TSNE(
        n_components=2, perplexity=params.perplexity, max_iter=params.max_iter,
        init=params.init, random_state=params.seed,
    ).fit_transform(np.asarray(x, np.float64))


def task_styles(tasks: list[str], ids: dict[str, int]) -> dict[str, tuple]:
    """Task -> RGBA colour: one hue per alignment ID, shades within it for its tasks."""
    import matplotlib

    groups = sorted({ids.get(t, -1) for t in tasks})
    cmap = matplotlib.colormaps["tab20" if len(groups) > 10 else "tab10"]
    out = {}
    for gi, g in enumerate(groups):
        members = [t for t in tasks if ids.get(t, -1) == g]
        base = np.array(cmap(gi % cmap.N))
        for j, t in enumerate(members):
            shade = 1.0 - 0.45 * j / max(len(members) - 1, 1) if len(members) > 1 else 1.0
            out[t] = (*(base[:3] * shade), 1.0)
    return out


def draw(db, run_id: str, out_dir: Path, params: TsneParams) -> list[Path]:
    """Write ``tsne-RUN_ID.png``, ``.pdf`` and ``.json`` (the parameters) into ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = db.get_run(run_id)
    snaps = latent_snapshots(db, run_id)
    (first_epoch, first), (last_epoch, last) = snaps[0], snaps[-1]
    data = {first_epoch: np.load(first), last_epoch: np.load(last)}
    ids = run["alignment_ids"]
    tasks = [str(t) for t in run["tasks"]]
    colours = task_styles(tasks, ids)

    fig, axes = plt.subplots(2, 2, figsize=(7.0, 6.4), constrained_layout=True)
    panels = [
        ("translation", first_epoch, "(a) translation layers"),
        ("translation", last_epoch, "(b) translation layers"),
        ("trunk", first_epoch, "(c) SAL policy (shared trunk)"),
        ("trunk", last_epoch, "(d) SAL policy (shared trunk)"),
    ]
    for ax, (kind, epoch, title) in zip(axes.flat, panels, strict=True):
        z = data[epoch]
        xy = embed(z[kind], params)
        labels, domains = z["task"].astype(str), z["domain"].astype(str)
        for t in tasks:
            m = labels == t
            if m.any():
                dom = domains[m][0]
                ax.scatter(xy[m, 0], xy[m, 1], s=9, color=colours[t], marker=_marker(dom),
                           linewidths=0, label=t)
        ax.set_title(f"{title}, epoch {epoch}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    # Legend ordered by alignment ID, so aligned tasks stand side by side.
    handles, names = axes.flat[0].get_legend_handles_labels()
    order = sorted(range(len(names)), key=lambda i: (ids.get(names[i], -1), names[i]))
    fig.legend(
        [handles[i] for i in order],
        [f"{ids.get(names[i], '?')}: {names[i]}" for i in order],
        loc="outside right center", fontsize=6, title="ID: task", title_fontsize=7, markerscale=1.5,
    )
    fig.suptitle(
        f"t-SNE of run {run_id} ({run['arch']}, {run['alignment']}, {run['ratio']}, seed {run['seed']}); "
        f"perplexity {params.perplexity:g}, seed {params.seed}, {params.max_iter} iterations, init {params.init}",
        fontsize=7,
    )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"tsne-{run_id}.png", out_dir / f"tsne-{run_id}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=200)
    plt.close(fig)
    meta = out_dir / f"tsne-{run_id}.json"
    meta.write_text(json.dumps({
        "run_id": run_id, "epochs": [first_epoch, last_epoch], "tsne": asdict(params),
        "latents": [str(first), str(last)],
    }, indent=2))
    return [*paths, meta]


def _marker(domain: str) -> str:
    """The registry's marker of ``domain`` (a square for a domain no longer registered)."""
    from salctl.envs.registry import DOMAINS

    d = DOMAINS.get(domain)
    return d.marker if d is not None else "s"
