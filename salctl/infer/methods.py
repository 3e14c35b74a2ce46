"""Cross-domain task-affinity matrices from a run trained with unique IDs.

- ``latent``: linear CKA (Kornblith et al., ICML 2019) between two tasks' shared-trunk outputs
  along their own deterministic episodes (`salctl.infer.probe`), rows paired by (episode,
  step): how the trunk's representation moves through an episode, whatever its coordinates.
  What the paper reads off Figure 7 by eye, as a number; it can only tell apart tasks whose
  episodes differ in their time course.
- ``affinity``: the mean of TAG's lookahead affinity (`salctl.affinity`) that the run measured
  every ``train.affinity_every`` gradient steps, over its newest epoch (``window="run"``: over
  the whole run). With the step on the action (the default space) it is measured within each
  domain, and two domains' blocks are matched by graph matching as for ``transfer``; with the
  step on the shared weights its cross-domain entries are used as they are.
- ``transfer``: the paper's own suggestion (5.3: compare what one task's behaviour does in
  another task). Within each domain, ``T[i, k]`` is the mean return in task k's environment
  acting with task i's ID; two domains' tasks are matched by graph matching, the permutation
  that makes the two domains' ``T`` (each z-scored over its off-diagonal entries) most alike.
  It needs IDs that carry the task (a policy that ignores its ID makes every row alike).

Each gives the run's task keys, an ``[n, n]`` matrix whose cross-domain entries score how well
task j stands for task i (larger: more alike), and what it used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from salctl.errors import SalctlError
from salctl.names import INFER_METHODS

METHODS = INFER_METHODS
"""Names for ``--method`` (`salctl.names`)."""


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


def latent_matrix(tasks: Sequence[str], trunk: dict[str, np.ndarray]) -> np.ndarray:
    """CKA between every two tasks' trunk outputs (``trunk[domain]`` ``[n_tasks, rows, width]``,
    domains in the order of ``tasks``)."""
    feats = [f for d in dict.fromkeys(k.split("/", 1)[0] for k in tasks) for f in trunk[d]]
    n = len(feats)
    m = np.eye(n)
    for i in range(n):
        for j in range(i + 1, n):
            m[i, j] = m[j, i] = linear_cka(feats[i], feats[j])
    return m


def _offdiag_z(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, np.float64)
    off = ~np.eye(len(t), dtype=bool)
    z = (t - t[off].mean()) / (t[off].std() + 1e-12) if off.any() else t * 0.0
    z[~off] = 0.0
    return z


def graph_match(ta: np.ndarray, tb: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """The permutation ``p`` (task i of A -> task p[i] of B, the smaller matrix padded with
    dummy tasks) minimising the squared difference of the two z-scored ``T`` over off-diagonal
    entries: exhaustive up to 7 tasks, else scipy's FAQ from 30 random starts. Returns ``p``
    for A's tasks and the margin of the best permutation over the runner-up (NaN for FAQ)."""
    import itertools

    a, b = _offdiag_z(ta), _offdiag_z(tb)
    n = max(len(a), len(b))
    a = np.pad(a, (0, n - len(a)))
    b = np.pad(b, (0, n - len(b)))
    if n <= 7:
        perms = np.array(list(itertools.permutations(range(n))))
        cost = np.array([((a - b[np.ix_(p, p)]) ** 2).sum() for p in perms])
        order = np.argsort(cost, kind="stable")
        margin = float(cost[order[1]] - cost[order[0]]) if len(order) > 1 else float("inf")
        return perms[order[0]][: len(ta)], margin
    from scipy.optimize import quadratic_assignment

    best = None
    for s in range(30):
        r = quadratic_assignment(a, b, method="faq", options={
            "maximize": True, "P0": "randomized", "rng": np.random.default_rng(seed + s)})
        if best is None or r.fun > best.fun:
            best = r
    return np.asarray(best.col_ind)[: len(ta)], float("nan")


def matched_matrix(tasks: Sequence[str], transfer: dict[str, np.ndarray]) -> tuple[np.ndarray, dict]:
    """A matrix over all tasks from one within-domain matrix ``T`` per domain (the transfer
    returns, or TAG's action-space affinity): within a domain its z-scored ``T``; between
    domains A and B, for task i of A and j of B, minus the squared difference of i's row and
    column of ``T_A`` and j's of ``T_B``, the other tasks put in correspondence by
    `graph_match`. Also the matched permutations' margins."""
    doms = list(dict.fromkeys(k.split("/", 1)[0] for k in tasks))
    offset = dict(zip(doms, np.cumsum([0, *(len(transfer[d]) for d in doms)])[:-1], strict=True))
    n = len(tasks)
    m = np.zeros((n, n))
    detail = {}
    for d in doms:
        z = _offdiag_z(transfer[d])
        o = offset[d]
        m[o:o + len(z), o:o + len(z)] = z
    for x, da in enumerate(doms):
        for db in doms[x + 1:]:
            za, zb = _offdiag_z(transfer[da]), _offdiag_z(transfer[db])
            p, margin = graph_match(transfer[da], transfer[db])
            detail[f"{da}->{db}"] = {"margin": None if np.isnan(margin) else round(margin, 3)}
            for i in range(len(za)):
                for j in range(len(zb)):
                    # Everyone else where the matching puts them; i in j's place.
                    rest = [(k, int(p[k])) for k in range(len(za)) if k != i and p[k] < len(zb) and p[k] != j]
                    diff = sum((za[i, k] - zb[j, pk]) ** 2 + (za[k, i] - zb[pk, j]) ** 2 for k, pk in rest)
                    score = -diff / max(len(rest), 1)
                    m[offset[da] + i, offset[db] + j] = m[offset[db] + j, offset[da] + i] = score
    return m, detail


WINDOWS = ("epoch", "run")
"""Which of a run's TAG measurements ``affinity`` averages: its newest epoch's, or all."""


def affinity_matrix(data: dict[str, np.ndarray], window: str = "epoch"
                    ) -> tuple[tuple[str, ...], str, np.ndarray, int]:
    """The mean TAG affinity in an affinity file's arrays (`salctl.training` writes ``tasks``,
    ``space``, ``sum``/``count`` and ``epoch_sum``/``epoch_count``; a file without ``space``
    holds the parameter-space affinity of the whole run): ``(tasks, space, mean, fewest
    measurements behind an entry the space measures)``."""
    if window not in WINDOWS:
        raise SalctlError(f"unknown affinity window {window!r}; valid: {', '.join(WINDOWS)}")
    tasks = tuple(np.asarray(data["tasks"]).astype(str).tolist())
    space = str(data["space"]) if "space" in data else "parameters"
    kind = "epoch_" if window == "epoch" and "epoch_sum" in data else ""
    count = np.asarray(data[kind + "count"])
    doms = np.array([k.split("/", 1)[0] for k in tasks])
    # The action space measures pairs within a domain; the parameter space every pair.
    needed = (doms[:, None] == doms[None, :]) if space == "action" else (doms[:, None] != doms[None, :])
    least = int(count[needed].min()) if needed.any() else 0
    if least == 0:
        raise SalctlError(f"the stored task affinities ({window} window) have no measurement "
                          "for some pair of tasks; train longer or with a smaller "
                          "train.affinity_every")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, np.asarray(data[kind + "sum"]) / np.maximum(count, 1), 0.0)
    return tasks, space, mean, least


def evidence(method: str, *, artifacts: Sequence[dict], run_dir: Path, config,
             alignment_ids: dict[str, int], episodes: int = 4, window: str = "epoch") -> Evidence:
    """The method's matrix for a stored run: the newest affinity file among its artifact rows
    (``kind``, ``epoch``, ``path``; ``window`` as in `affinity_matrix`), or episodes of its
    newest checkpoint's policy. Raises a one-line `SalctlError` naming what is missing."""
    if method not in METHODS:
        raise SalctlError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if window not in WINDOWS:
        raise SalctlError(f"unknown affinity window {window!r}; valid: {', '.join(WINDOWS)}")
    tasks = tuple(config.tasks)
    if method == "affinity":
        rows = sorted((a for a in artifacts if a["kind"] == "affinity"),
                      key=lambda a: a["epoch"] or 0)
        if not rows:
            raise SalctlError("the run has no stored affinity (train it with "
                              "train.affinity_every > 0)")
        path = Path(rows[-1]["path"])
        if not path.is_file():
            raise SalctlError(f"{path}: the run's affinity file is missing")
        with np.load(path) as f:
            data = {k: f[k] for k in f.files}
        tasks, space, m, least = affinity_matrix(data, window)
        detail = {"epoch": int(rows[-1]["epoch"]), "source": path.name, "window": window,
                  "measurements": least, "space": space}
        if space == "action":
            dom_of = [k.split("/", 1)[0] for k in tasks]
            blocks = {}
            for d in dict.fromkeys(dom_of):
                idx = [i for i, x in enumerate(dom_of) if x == d]
                blocks[d] = m[np.ix_(idx, idx)]
            m, detail["matching"] = matched_matrix(tasks, blocks)
            detail["affinities"] = {d: [[float(f"{v:.6g}") for v in row] for row in b]
                                    for d, b in blocks.items()}
            detail["measure"] = ("TAG lookahead affinity with the step on the action (-min Q at "
                                 "the batch's actions) within each domain, matched across "
                                 "domains by graph matching")
        else:
            detail["measure"] = ("TAG lookahead affinity: actor loss, a plain gradient step on "
                                 "the shared weights")
        return Evidence(method, tasks, m, detail)
    from salctl.infer.probe import probe

    got = probe(Path(run_dir), config, alignment_ids, trunk=method == "latent",
                transfer=method == "transfer", episodes=episodes)
    order = [k for s in got["specs"] for k in s.task_keys]
    detail = {"source": got["checkpoint"], "episodes_per_task": episodes,
              "episode_steps": {s.name: s.max_episode_steps for s in got["specs"]}}
    if method == "latent":
        m = latent_matrix(order, got["trunk"])
        detail["measure"] = "linear CKA of the shared trunk's outputs along each task's own episodes"
    else:
        m, more = matched_matrix(order, got["transfer"])
        detail["measure"] = ("ID-swap return matrices within each domain, matched across "
                             "domains by graph matching")
        detail["matching"] = more
        detail["returns"] = {d: np.round(t, 3).tolist() for d, t in got["transfer"].items()}
    return Evidence(method, tuple(order), m, detail)
