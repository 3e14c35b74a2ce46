"""From a cross-domain task-affinity matrix to an alignment: which tasks share a task ID.

The matrix is over a run's tasks (every domain's, in the run's order); only entries between
tasks of different domains matter. Entries are made comparable across methods by their z-score
among all cross-domain entries (how many standard deviations a pair stands above the mean
pair), and a pair can share an ID only when its z-score reaches the threshold.

- Two domains: the one-to-one matching of largest total affinity (the Hungarian method,
  `scipy.optimize.linear_sum_assignment`), then the pairs below the threshold are dropped.
- Three or more: groups grow greedily from the strongest pair down; two groups merge when they
  have no domain in common and every cross pair of the merged group reaches the threshold
  (complete linkage), so a group holds at most one task per domain.

Every task outside a group keeps an ID of its own; so do the registered tasks the run lacks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from salctl.envs.registry import all_task_keys
from salctl.errors import SalctlError


def _domain(key: str) -> str:
    return key.split("/", 1)[0]


@dataclass(frozen=True)
class Pair:
    """An aligned pair of tasks of two domains, with the affinity and z-score that joined them."""

    a: str
    b: str
    affinity: float
    z: float


def cross_mask(tasks: Sequence[str]) -> np.ndarray:
    """``[n, n]`` True where the two tasks belong to different domains."""
    doms = np.array([_domain(k) for k in tasks])
    return doms[:, None] != doms[None, :]


def symmetric(matrix: np.ndarray) -> np.ndarray:
    """``(M + M^T) / 2``: an affinity measured in both directions (TAG's is not symmetric)."""
    m = np.asarray(matrix, dtype=np.float64)
    return (m + m.T) / 2.0


def z_scores(tasks: Sequence[str], matrix: np.ndarray) -> np.ndarray:
    """Each cross-domain entry of the symmetrised matrix as a z-score among all of them (NaN
    within a domain)."""
    m = symmetric(matrix)
    mask = cross_mask(tasks)
    if not mask.any():
        raise SalctlError("the run has tasks of one domain only: there is nothing to align")
    vals = m[mask]
    sd = float(vals.std())
    z = np.full(m.shape, np.nan)
    z[mask] = (vals - vals.mean()) / (sd if sd > 0 else 1.0)
    return z


def match(tasks: Sequence[str], matrix: np.ndarray, threshold: float) -> list[list[str]]:
    """Groups of tasks (two or more, at most one per domain) to share an ID; see the module
    docstring. Groups and their tasks come in the run's task order."""
    tasks = list(tasks)
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (len(tasks), len(tasks)):
        raise SalctlError(f"affinity matrix is {m.shape}, expected {len(tasks)} x {len(tasks)}")
    if not np.isfinite(m).all():
        raise SalctlError("affinity matrix has a NaN or infinite entry")
    z = z_scores(tasks, m)
    doms = list(dict.fromkeys(_domain(k) for k in tasks))
    index = {k: i for i, k in enumerate(tasks)}
    if len(doms) == 2:
        from scipy.optimize import linear_sum_assignment

        rows = [i for i, k in enumerate(tasks) if _domain(k) == doms[0]]
        cols = [i for i, k in enumerate(tasks) if _domain(k) == doms[1]]
        sub = symmetric(m)[np.ix_(rows, cols)]
        r, c = linear_sum_assignment(sub, maximize=True)
        groups = [[tasks[rows[i]], tasks[cols[j]]] for i, j in zip(r, c, strict=True)
                  if z[rows[i], cols[j]] >= threshold]
    else:
        groups = {k: [k] for k in tasks}  # task -> its group (shared list objects)
        order = sorted(((z[i, j], i, j) for i in range(len(tasks)) for j in range(i + 1, len(tasks))
                        if not np.isnan(z[i, j]) and z[i, j] >= threshold), reverse=True)
        for _, i, j in order:
            gi, gj = groups[tasks[i]], groups[tasks[j]]
            if gi is gj or {_domain(k) for k in gi} & {_domain(k) for k in gj}:
                continue
            if all(z[index[a], index[b]] >= threshold for a in gi for b in gj):
                merged = gi + gj
                for k in merged:
                    groups[k] = merged
        seen, out = set(), []
        for k in tasks:
            g = groups[k]
            if len(g) > 1 and id(g) not in seen:
                seen.add(id(g))
                out.append(g)
        groups = out
    groups = [sorted(g, key=index.__getitem__) for g in groups]
    return sorted(groups, key=lambda g: index[g[0]])


def pairs_of(tasks: Sequence[str], matrix: np.ndarray, groups: Sequence[Sequence[str]]) -> list[Pair]:
    """Every cross-domain pair inside the groups, with its affinity and z-score."""
    index = {k: i for i, k in enumerate(tasks)}
    m, z = symmetric(matrix), z_scores(tasks, matrix)
    return [Pair(a, b, float(m[index[a], index[b]]), float(z[index[a], index[b]]))
            for g in groups for n, a in enumerate(g) for b in g[n + 1:]]


def ids_from_groups(tasks: Sequence[str], groups: Sequence[Sequence[str]]) -> dict[str, int]:
    """Task key -> ID for every registered task: IDs in the run's task order, a group's tasks
    sharing the ID of its first, every other task (run or not) an ID of its own."""
    group_of = {k: tuple(g) for g in groups for k in g}
    ids: dict[str, int] = {}
    nxt = 0
    for k in [*tasks, *(k for k in all_task_keys() if k not in set(tasks))]:
        if k in ids:
            continue
        for member in group_of.get(k, (k,)):
            ids[member] = nxt
        nxt += 1
    return {k: ids[k] for k in all_task_keys() if k in ids}
