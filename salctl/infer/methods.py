"""Cross-domain task-affinity matrices from what a run trained with unique IDs stored.

- ``latent``: linear CKA (Kornblith et al., ICML 2019) between two tasks' shared-trunk outputs
  along their evaluation episodes: the latents the run keeps for t-SNE (paper 4.6, Figure 7) are
  the first ``train.latent_states`` states of each task's first evaluation episode, so row t of
  task i and row t of task j are both "t steps into the episode", and CKA compares how the
  trunk's representation moves along the two episodes, whatever its coordinates. What the paper
  reads off Figure 7 by eye, as a number.
- ``affinity``: the running mean of TAG's lookahead affinity (`salctl.infer.tag`) that the run
  measured every ``train.affinity_every`` gradient steps.

Each returns the run's task keys, the ``[n, n]`` matrix (rows i, columns j) and what it used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from salctl.errors import SalctlError

METHODS = ("latent", "affinity")
"""Names for ``--method``."""


@dataclass(frozen=True)
class Evidence:
    """A method's matrix over ``tasks`` and what produced it."""

    method: str
    tasks: tuple[str, ...]
    matrix: np.ndarray
    detail: dict


def linear_cka(x: np.ndarray, y: np.ndarray) -> float:
    """Linear CKA of two representations of the same ``n`` rows (``[n, p]``, ``[n, q]``)."""
    x = np.asarray(x, np.float64) - np.mean(x, axis=0)
    y = np.asarray(y, np.float64) - np.mean(y, axis=0)
    num = np.linalg.norm(y.T @ x) ** 2
    den = np.linalg.norm(x.T @ x) * np.linalg.norm(y.T @ y)
    return float(num / den) if den > 0 else 0.0


def latent_matrix(latents: dict[str, np.ndarray], layer: str = "trunk") -> tuple[tuple[str, ...], np.ndarray]:
    """CKA between every two tasks' ``layer`` latents in a latents file's arrays (``task``,
    ``translation``, ``trunk``), rows paired by their order within each task."""
    tasks_col = np.asarray(latents["task"]).astype(str)
    tasks = tuple(dict.fromkeys(tasks_col.tolist()))
    feats = [np.asarray(latents[layer])[tasks_col == k] for k in tasks]
    rows = min(len(f) for f in feats)
    if rows < 3:
        raise SalctlError(f"the stored latents have {rows} state(s) for some task; "
                          "need at least 3 (train.latent_states)")
    feats = [f[:rows] for f in feats]
    n = len(tasks)
    m = np.eye(n)
    for i in range(n):
        for j in range(i + 1, n):
            m[i, j] = m[j, i] = linear_cka(feats[i], feats[j])
    return tasks, m


def affinity_matrix(data: dict[str, np.ndarray]) -> tuple[tuple[str, ...], np.ndarray, int]:
    """The mean TAG affinity in an affinity file's arrays (``tasks``, ``sum``, ``count``), and
    the fewest measurements behind a cross-domain entry."""
    tasks = tuple(np.asarray(data["tasks"]).astype(str).tolist())
    count = np.asarray(data["count"])
    doms = np.array([k.split("/", 1)[0] for k in tasks])
    cross = doms[:, None] != doms[None, :]
    least = int(count[cross].min()) if cross.any() else 0
    if least == 0:
        raise SalctlError("the stored task affinities have no measurement for some pair of "
                          "tasks; train longer or with a smaller train.affinity_every")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, np.asarray(data["sum"]) / np.maximum(count, 1), 0.0)
    return tasks, mean, least


def from_artifacts(method: str, artifacts: Sequence[dict]) -> Evidence:
    """The method's matrix from a run's artifact rows (``kind``, ``epoch``, ``path``): the
    newest latents or affinity file. Raises a one-line `SalctlError` naming what is missing."""
    if method not in METHODS:
        raise SalctlError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    kind = "latents" if method == "latent" else "affinity"
    rows = sorted((a for a in artifacts if a["kind"] == kind), key=lambda a: a["epoch"] or 0)
    if not rows:
        hint = ("its first and last epochs store them" if kind == "latents"
                else "train it with train.affinity_every > 0")
        raise SalctlError(f"the run has no stored {kind} ({hint})")
    row = rows[-1]
    path = Path(row["path"])
    if not path.is_file():
        raise SalctlError(f"{path}: the run's {kind} file is missing")
    with np.load(path) as f:
        data = {k: f[k] for k in f.files}
    detail = {"epoch": int(row["epoch"]), "source": path.name}
    if method == "latent":
        tasks, m = latent_matrix(data)
        detail.update(layer="trunk", measure="linear CKA over time-aligned evaluation states",
                      states_per_task=int(min(np.sum(data["task"].astype(str) == k) for k in tasks)))
    else:
        tasks, m, least = affinity_matrix(data)
        detail.update(measure="TAG lookahead affinity, actor loss, shared trunk",
                      measurements=least)
    return Evidence(method, tasks, m, detail)
