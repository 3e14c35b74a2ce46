"""A finished mini table1 study written the way `salctl study run` writes one, without training:
a results database with each procedure's run (seed 0), a few recorded epochs, and latents files
in the runs' directories beside it. Cheap enough for tests of what reads a study."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from salctl.records import EpochRecord, TaskEpoch

POINTS = 6
"""Latent states per task in each latents file (t-SNE needs perplexity below the total)."""


def make_study(root: Path, epochs: int = 2) -> tuple[Path, dict[str, str]]:
    """``root/results.db`` and ``root/runs/RUN_ID/``: procedure key -> its run id. The SAL runs
    store latents at their first and last epoch, as training does."""
    from salctl import studies
    from salctl.db import ResultsDB
    from salctl.launch import create_run

    study, scale = studies.get_study("table1"), studies.get_scale("mini")
    db = root / "results.db"
    ids: dict[str, str] = {}
    rng = np.random.default_rng(0)
    with ResultsDB(str(db)) as store:
        for p in study.procedures:
            plan = studies.plan_procedure(study, scale, p, [0])[0]
            run_id = create_run(store, plan, root / "runs")
            run_dir = Path(store.get_run(run_id)["run_dir"])
            run_dir.mkdir(parents=True)
            tasks = list(plan.config.tasks)
            assert store.claim_run(run_id, "test")
            for e in range(1, epochs + 1):
                store.record_epoch(run_id, EpochRecord(
                    epoch=e, env_steps=1000 * e, gradient_steps=100 * e, wall_time_s=1.0,
                    shares={"mw": 0.5, "fk": 0.5},
                    tasks=tuple(TaskEpoch(t, 3 * e + i, 10, 1.0 * e, 1000 * e, 50_000 * e)
                                for i, t in enumerate(tasks)),
                ))
                if plan.config.arch == "sal" and e in (1, epochs):
                    path = run_dir / f"latents-{e:04d}.npz"
                    n = POINTS * len(tasks)
                    np.savez(path, translation=rng.normal(size=(n, 4)), trunk=rng.normal(size=(n, 4)),
                             task=np.repeat(tasks, POINTS),
                             domain=np.repeat([t.split("/", 1)[0] for t in tasks], POINTS))
                    store.add_artifact(run_id, e, "latents", str(path), {"epoch": e, "points": n})
            store.finish_run(run_id, "completed")
            ids[p.key] = run_id
    return db, ids
