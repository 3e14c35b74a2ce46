"""An inferred alignment as a file (the alignment YAML, with the evidence kept) and as a plot."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from salctl.alignments import dump_alignment
from salctl.infer.matching import Pair, ids_from_groups


def _sig(v: float) -> float:
    """Six significant digits (TAG's affinities on the shared weights are of order 1e-7)."""
    return float(f"{float(v):.6g}")


def inferred_yaml(name: str, method: str, run_id: str, tasks: Sequence[str], matrix: np.ndarray,
                  groups: Sequence[Sequence[str]], pairs: Sequence[Pair], threshold: float,
                  detail: dict) -> str:
    """The alignment file: ``ids`` as any alignment has, plus an ``inferred`` section saying
    which method and run produced it, with the threshold, the pairs and the whole matrix."""
    import yaml

    joined = "; ".join("~".join(g) for g in groups) or "no pair above the threshold"
    description = (f"Inferred by `salctl alignment infer --method {method}` from run {run_id} "
                   f"(z-score threshold {threshold:g}): {joined}. Every other task has an ID of "
                   "its own.")
    head = dump_alignment(name, description, ids_from_groups(tasks, groups))
    evidence = {
        "inferred": {
            "method": method,
            "run": run_id,
            "threshold": float(threshold),
            **detail,
            "pairs": [{"tasks": [p.a, p.b], "affinity": _sig(p.affinity),
                       "z": round(p.z, 3)} for p in pairs],
            "tasks": list(tasks),
            "matrix": [[_sig(v) for v in row] for row in np.asarray(matrix)],
        }
    }
    return head + yaml.safe_dump(evidence, sort_keys=False, width=100, default_flow_style=None)


def plot_matrix(path: Path, tasks: Sequence[str], matrix: np.ndarray,
                groups: Sequence[Sequence[str]], title: str) -> Path:
    """A labelled heatmap of ``matrix`` with the domains' blocks ruled off and each aligned
    pair boxed; written as PNG (or whatever ``path``'s suffix names)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    m = np.asarray(matrix, dtype=np.float64)
    n = len(tasks)
    size = max(5.0, 0.32 * n + 2.5)
    fig, ax = plt.subplots(figsize=(size + 1.2, size))
    im = ax.imshow(m, cmap="viridis")
    ax.set_xticks(range(n), tasks, rotation=90, fontsize=7)
    ax.set_yticks(range(n), tasks, fontsize=7)
    doms = [k.split("/", 1)[0] for k in tasks]
    for i in range(1, n):
        if doms[i] != doms[i - 1]:
            ax.axhline(i - 0.5, color="white", lw=1.5)
            ax.axvline(i - 0.5, color="white", lw=1.5)
    index = {k: i for i, k in enumerate(tasks)}
    for g in groups:
        for a in g:
            for b in g:
                if a != b:
                    ax.add_patch(Rectangle((index[b] - 0.5, index[a] - 0.5), 1, 1, fill=False,
                                           edgecolor="red", lw=1.5))
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("task j (affected)")
    ax.set_ylabel("task i")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
