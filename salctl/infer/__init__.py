"""Task alignments inferred from data: which tasks of different domains should share a task ID
(the open problem of the paper's section 5.1).

A run trained with unique IDs yields a cross-domain task-affinity matrix (`salctl.infer.methods`);
`salctl.infer.matching` turns it into a one-to-one alignment; `salctl.infer.output` writes the
alignment file with its evidence and draws the matrix. docs/alignment-inference.md describes the
methods and what they found on the toy pair and the real domains.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Inferred", "infer_from_run"]


@dataclass(frozen=True)
class Inferred:
    """An inferred alignment: the evidence, the groups that share an ID, and their pairs."""

    run_id: str
    evidence: object
    groups: list
    pairs: list
    threshold: float

    def yaml(self, name: str) -> str:
        from salctl.infer.output import inferred_yaml

        ev = self.evidence
        return inferred_yaml(name, ev.method, self.run_id, ev.tasks, ev.matrix, self.groups,
                             self.pairs, self.threshold, ev.detail)


def check_unique(run_id: str, alignment: str, ids: dict[str, int]) -> None:
    """Refuse, in one line, a run whose tasks shared one-hot IDs: its latents and affinities
    already carry that alignment."""
    from salctl.errors import SalctlError

    values = list(ids.values())
    shared = sorted(k for k in ids if values.count(ids[k]) > 1)
    if shared:
        raise SalctlError(f"run {run_id} was trained with alignment {alignment!r}, in which "
                          f"{', '.join(shared[:3])} share IDs; inference needs a run with unique IDs")


def infer_from_run(db, run_id: str, method: str, threshold: float, window: str = "epoch") -> Inferred:
    """Infer an alignment from a stored run (see `salctl.infer.methods`); writes nothing."""
    from salctl.config import RunConfig
    from salctl.infer.matching import match, pairs_of
    from salctl.infer.methods import evidence

    row = db.get_run(run_id)
    check_unique(run_id, row["config"].get("alignment", ""), row["alignment_ids"])
    ev = evidence(method, artifacts=db.artifacts(run_id), run_dir=row["run_dir"],
                  config=RunConfig.from_dict(row["config"]), alignment_ids=row["alignment_ids"],
                  window=window)
    groups = match(ev.tasks, ev.matrix, threshold)
    return Inferred(run_id, ev, groups, pairs_of(ev.tasks, ev.matrix, groups), threshold)
