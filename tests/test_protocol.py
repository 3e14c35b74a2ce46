"""The paper preset follows the paper wherever the paper states a value (docs/protocol.md)."""

from __future__ import annotations

import inspect

import pytest

from salctl.archs import ARCHS, default_alignment
from salctl.presets import PRESETS

PAPER = PRESETS["paper"]


def test_evaluation_is_100_episodes_every_50000_gradient_steps():
    # Appendix D: "100 episodes per task with 50,000 gradient steps each".
    t = PAPER.train
    assert t.eval_episodes == 100
    assert t.steps_per_epoch * t.updates_per_step == 50_000


def test_single_domain_baseline_uses_one_hot_task_ids():
    # Appendix D: "the task identifier t is a one-hot encoding of the task".
    singles = [name for name, spec in ARCHS.items() if spec.single_domain]
    assert singles and all(default_alignment(a) == "unique" for a in singles)


def test_each_domain_has_its_own_optimizer_over_translation_head_and_trunk():
    # Section 3.3: "The optimizer for each domain i is operating on the translation layer, the
    # action head, and the shared policy parameters".
    assert PAPER.sac.actor_update == "per-domain"


def test_sal_with_the_manual_alignment():
    # Sections 3 and 4.4 (Table 3): SAL with the manual task alignment.
    assert PAPER.arch == "sal"
    assert (PAPER.alignment or default_alignment(PAPER.arch)) == "manual"


def test_ratio_schedules_start_at_90_10_and_end_at_50_50():
    # Section 4.5: "90% of the data from domain i and 10% of the data from domain j ... towards
    # a 50/50 split".
    from salctl.ratio import HIGH_START, shares

    assert HIGH_START == 0.9
    assert shares("high-fk", ["mw", "fk"], 0.0, PAPER.train.ratio_ramp)["fk"] == 0.9
    assert shares("high-fk", ["mw", "fk"], 1.0, PAPER.train.ratio_ramp)["fk"] == 0.5


def test_the_ramp_is_the_papers_at_every_scale_and_stored_runs_keep_theirs():
    """The ratio moves over the paper preset's 2M gradient steps at every scale, so a short run
    stays in the paper's early regime; a run stored before the field ramped over its own length."""
    from salctl.config import RunConfig
    from salctl.presets import PRESETS
    from salctl.ratio import ramp_progress, shares

    t = PAPER.train
    assert t.ratio_ramp_steps == t.epochs * t.steps_per_epoch * t.updates_per_step == 2_000_000
    assert {p.train.ratio_ramp_steps for p in PRESETS.values()} == {2_000_000}
    # A cpu-scale run: 40k steps per task, of which 1k warm-up, ends near 89/11.
    end = ramp_progress(2_000_000, 39_000, 1.0)
    assert shares("high-fk", ["mw", "fk"], end)["fk"] == pytest.approx(0.9 - 0.4 * 39 / 2000)
    assert ramp_progress(2_000_000, 2_000_000, 0.1) == ramp_progress(2_000_000, 3_000_000, 1) == 1
    # Stored before ratio_ramp_steps existed: the ramp over the run's own length.
    stored = PRESETS["cpu"].to_dict()
    del stored["train"]["ratio_ramp_steps"]
    old = RunConfig.from_dict(stored).train
    assert old.ratio_ramp_steps == 0
    assert ramp_progress(old.ratio_ramp_steps, 39_000, 1.0, old.ratio_ramp) == 1.0
    assert ramp_progress(0, 10, 0.25, 0.5) == 0.5


def test_tables_count_to_90_percent_success():
    # Appendix D: "we choose a success threshold of 90%".
    from salctl.reports.tables import build_tables

    assert inspect.signature(build_tables).parameters["threshold"].default == 0.9


def test_per_task_temperatures():
    # Appendix B.1: "an entropy term for each of the N tasks".
    from learner_specs import FK, MW, NET, NUM_IDS

    from salctl.sac import MultiTaskSAC

    agent = MultiTaskSAC((MW, FK), NUM_IDS, "sal", NET, PAPER.sac, "cpu", 0)
    assert len(agent.log_alpha) == MW.n_tasks + FK.n_tasks


def test_kitchen_success_radius_and_rewards_follow_appendix_e_and_table_2():
    from salctl.envs.fk import SUCCESS_RADIUS, TASKS

    assert SUCCESS_RADIUS == 0.05
    table2 = {
        "microwave": "door-open", "right-hinge-cabinet": "door-open",
        "left-hinge-cabinet": "door-open", "light-switch": "sweep",
        "top-right-burner": "dial-turn", "top-left-burner": "dial-turn",
        "bottom-right-burner": "dial-turn", "bottom-left-burner": "dial-turn",
        "slide-cabinet": "push", "kettle": "pick-place",
    }
    assert {t: d.reward for t, d in TASKS.items()} == table2
