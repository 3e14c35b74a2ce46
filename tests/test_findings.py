"""The findings of a table1 study: areas under the learning curves, treated minus single, with
a bootstrap interval over seeds, and the verdict against the paper's direction."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pandas as pd
import pytest

from salctl.errors import SalctlError
from salctl.reports.findings import (
    CLAIMS,
    CONTROLS,
    NOT_FINITE,
    claims_for,
    findings,
    render_md,
    to_dicts,
)
from salctl.reports.selection import RunInfo
from salctl.studies import get_study

TASKS = ["mw/drawer-close-v3", "fk/slide-cabinet"]
SAMPLES = {"high-fk": 0.5}
"""Millions of a task's samples updated per epoch, by procedure (else 1): High FK gives each
Meta-World task fewer."""


def _sel(curves: dict[tuple[str, int], dict[str, list[float]]], completed: set[str] = frozenset(),
         held: set[str] = frozenset()):
    """A selection of runs: (procedure, seed) -> task -> success per epoch (return = 100 x,
    samples updated `SAMPLES` million per epoch); the procedures in ``completed`` have completed
    their runs (those in ``held`` too, before their last epoch, once they held 90%), the others
    are still training."""
    rows, procedure_of = [], {}
    for (proc, seed), tasks in curves.items():
        run_id = f"{proc}-{seed}"
        procedure_of[run_id] = proc
        for task, values in tasks.items():
            for epoch, v in enumerate(values, 1):
                rows.append({"run_id": run_id, "seed": seed, "epoch": epoch, "task": task,
                             "success_rate": v, "mean_return": 100 * v,
                             "samples_updated": epoch * 1_000_000 * SAMPLES.get(proc, 1),
                             "task_env_steps": epoch * 1000})
    runs = [RunInfo(r, int(r.rsplit("-", 1)[1]), "completed" if p in completed | held else "running",
                    tuple(curves[(p, int(r.rsplit("-", 1)[1]))]), p in held)
            for r, p in procedure_of.items()]
    columns = [SimpleNamespace(runs=runs)]
    return SimpleNamespace(frame=pd.DataFrame(rows), tasks=TASKS, columns=columns), procedure_of


def _by(rows, claim_key, metric="success AUC"):
    claim = next(c for c in CLAIMS if c.key == claim_key)
    return next(r for r in rows if r.claim == claim.claim and r.metric == metric)


def _faster_and_slower(seeds: int):
    curves = {}
    for seed in range(seeds):
        curves[("single-mw", seed)] = {"mw/drawer-close-v3": [0.0, 0.2 + 0.05 * seed, 0.5]}
        curves[("single-fk", seed)] = {"fk/slide-cabinet": [0.0, 0.1, 0.3 + 0.05 * seed]}
        # High FK: drawer-close faster than single (the paper's side); High MW: the slide
        # cabinet slower (against the paper).
        curves[("high-fk", seed)] = {"mw/drawer-close-v3": [0.5, 0.9, 1.0 - 0.05 * seed],
                                     "fk/slide-cabinet": [0.0, 0.1, 0.3]}
        curves[("high-mw", seed)] = {"mw/drawer-close-v3": [0.0, 0.2, 0.5],
                                     "fk/slide-cabinet": [0.0, 0.0, 0.05 * seed]}
    return findings(*_sel(curves), TASKS)


def test_a_faster_treated_procedure_agrees_and_a_slower_one_goes_against():
    rows = _faster_and_slower(5)
    dc = _by(rows, "drawer-close-high-fk")
    # Every treated seed above every single seed: the most extreme of 252 splits, and its mirror.
    assert dc.verdict == "agrees with the paper" and dc.low > 0
    assert dc.p == pytest.approx(2 / 252) and dc.smallest_p == pytest.approx(2 / 252)
    # Areas: (0.5 + 0.9 + 1.0 - 0.05 s) / 3 against (0.2 + 0.05 s + 0.5) / 3, over seeds 0-4.
    assert dc.difference == pytest.approx((2.4 - 0.1) / 3 - 0.8 / 3, abs=1e-9)
    sc = _by(rows, "slide-cabinet-high-mw")
    assert sc.verdict == "against the paper" and sc.high < 0
    assert _by(rows, "slide-cabinet-high-mw", "return AUC").verdict == "against the paper"
    assert (dc.treated_seeds, dc.single_seeds) == ([0, 1, 2, 3, 4], [0, 1, 2, 3, 4])
    # 50/50 was not run: its finding says so.
    assert {r.verdict for r in rows if r.treated == "50-50"} == {"no finished run of 50-50 yet"}
    assert "| drawer-close learns faster under High FK than single" in render_md(rows)


def test_three_seeds_against_three_cannot_reach_a_verdict_and_say_so():
    """The same separation at 3 seeds a side: the smallest exact p is 2 / 20 = 0.10."""
    dc = _by(_faster_and_slower(3), "drawer-close-high-fk")
    assert dc.p == pytest.approx(0.1) and dc.low > 0  # the interval alone would have said "agrees"
    assert dc.verdict == ("no verdict possible: 3 against 3 seeds cannot reach p <= 0.05 "
                          "(the smallest exact p is 0.10; p = 0.10)")


def test_equal_procedures_are_inconclusive_and_one_seed_has_no_interval():
    same = {"mw/drawer-close-v3": [0.1, 0.5], "fk/slide-cabinet": [0.0, 0.2]}
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.1 * s, 0.5]} for s in range(5)}
    curves |= {("single-fk", s): {"fk/slide-cabinet": [0.0, 0.1 * s]} for s in range(5)}
    curves |= {("50-50", s): same for s in range(5)}
    curves |= {("high-fk", 0): same}
    rows = findings(*_sel(curves), TASKS)
    alone = _by(rows, "alignment-alone")
    assert alone.verdict == f"inconclusive: p = {alone.p:.2f} > 0.05" and alone.p > 0.5
    one = _by(rows, "high-fk-kitchen")
    assert one.verdict == "too few seeds for an interval" and one.low is None


def test_areas_cover_only_the_epochs_every_compared_run_has():
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.0, 0.0, 1.0]} for s in range(2)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.0, 0.0]} for s in range(2)}  # still going
    rows = findings(*_sel(curves), TASKS)
    dc = _by(rows, "drawer-close-high-fk")
    assert dc.epochs == 2 and dc.difference == 0.0


def test_no_success_on_either_side_is_equal_not_inconclusive():
    # The kitchen at CPU scale: every seed of both procedures at 0; the interval [0, 0] is no
    # evidence either way, and the verdict must say the sides are equal.
    zero = {"fk/slide-cabinet": [0.0, 0.0, 0.0]}
    curves = {("single-fk", s): zero for s in range(3)}
    curves |= {("high-mw", s): zero for s in range(3)}
    # Beside it, equal means but different seeds: still inconclusive.
    curves |= {("single-mw", s): {"mw/drawer-close-v3": [0.1 * s, 0.0, 0.0]} for s in range(3)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.1 * (2 - s), 0.0, 0.0],
                                "fk/slide-cabinet": [0.0, 0.0, 0.0]} for s in range(3)}
    rows = findings(*_sel(curves), TASKS)
    sc = _by(rows, "slide-cabinet-high-mw")
    assert sc.verdict.startswith("equal") and (sc.low, sc.high, sc.difference) == (0.0, 0.0, 0.0)
    md = render_md([sc])
    assert "| 0.000 | 1.000 | equal" in md and "[" not in md.split("|")[-4]
    assert _by(rows, "drawer-close-high-fk").verdict.startswith(
        "no verdict possible: 3 against 3 seeds")


def test_samples_to_the_threshold_count_only_seeds_that_reached_it_and_fewer_is_faster():
    # drawer-close: single reaches 90% at epoch 2 or 3; High FK at epoch 3 on every seed, but at
    # half a million samples per epoch: fewer samples, the paper's side (Table 4), though later
    # in epochs (its success AUC is lower).
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.0, 0.9 if s else 0.5, 1.0]} for s in range(5)}
    curves |= {("single-fk", s): {"fk/slide-cabinet": [0.0, 0.0, 0.3]} for s in range(5)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.0, 0.0, 0.9],
                                "fk/slide-cabinet": [0.0, 0.0, 0.9 if s < 2 else 0.0]} for s in range(5)}
    rows = findings(*_sel(curves), TASKS)
    dc = _by(rows, "drawer-close-high-fk", "samples to 90% (M)")
    # High FK: 1.5M on every seed; single: 3M (seed 0), 2M (seeds 1-4).
    assert (dc.treated_mean, dc.single_mean) == (1.5, pytest.approx(11 / 5))
    assert dc.verdict == "agrees with the paper" and dc.high < 0
    assert _by(rows, "drawer-close-high-fk").verdict == "against the paper"  # by area: later
    # In env steps High FK is slower (3k on every seed against 2.2k): the two measures
    # disagree, and the samples row says why.
    steps = _by(rows, "drawer-close-high-fk", "env steps to 90% (k)")
    assert (steps.treated_mean, steps.single_mean) == (3.0, pytest.approx(2.2))
    assert steps.verdict == "against the paper" and not steps.note
    assert dc.note.startswith("the measures disagree: fewer samples but more env steps")
    assert "smaller share of each batch" in render_md([dc])
    # The kitchen: High FK's seeds 0 and 1 reached 90% in the slide cabinet, no single seed did.
    fk = _by(rows, "high-fk-kitchen", "samples to 90% (M)")
    assert fk.treated_seeds == [0, 1] and fk.verdict == "no seed of single reached 90% in every task"
    sc = next(r for r in findings(*_sel(curves), TASKS, threshold=0.3)
              if r.metric == "samples to 30% (M)" and r.claim.startswith("High FK speeds"))
    assert (sc.treated_seeds, sc.single_seeds) == ([0, 1], [0, 1, 2, 3, 4])
    # A procedure with no run says so by every measure, not that it never reached the threshold.
    assert {r.verdict for r in rows if r.treated == "50-50"} == {"no finished run of 50-50 yet"}
    assert "| samples to 90% (M) | mw/drawer-close-v3 | 3 | high-fk 1.50 (5) | single 2.20 (5) | -0.70 [" in render_md(rows)


def test_more_samples_but_fewer_env_steps_is_put_down_to_a_larger_share(monkeypatch):
    """The other way round from High FK on drawer-close: High MW reaches 90% on the slide
    cabinet at its first evaluation, single at its second, but High MW's larger share of each
    batch has consumed 3M of the task's samples by then, single's 2M."""
    monkeypatch.setitem(SAMPLES, "high-mw", 3.0)
    curves = {("single-fk", s): {"fk/slide-cabinet": [0.0, 0.9, 1.0]} for s in range(3)}
    curves |= {("single-mw", s): {"mw/drawer-close-v3": [0.9, 1.0, 1.0]} for s in range(3)}
    curves |= {("high-mw", s): {"mw/drawer-close-v3": [0.9, 1.0, 1.0],
                                "fk/slide-cabinet": [0.9, 1.0, 1.0]} for s in range(3)}
    rows = findings(*_sel(curves), TASKS)
    sc = _by(rows, "slide-cabinet-high-mw", "samples to 90% (M)")
    assert (sc.treated_mean, sc.single_mean) == (3.0, 2.0)
    assert _by(rows, "slide-cabinet-high-mw", "env steps to 90% (k)").difference == -1.0
    assert sc.note.startswith("the measures disagree: more samples but fewer env steps than single")
    assert "larger share of each batch consumes more of the task's samples per env step" in sc.note


def test_the_joint_step_control_is_measured_against_sal_at_50_50_on_all_tasks_and_each():
    """The control has no paper side: its verdict says which procedure is higher, and it is
    measured against SAL at 50/50, not against the single-domain learners."""
    curves = {}
    for seed in range(5):
        curves[("50-50", seed)] = {"mw/drawer-close-v3": [0.5, 0.9, 1.0 - 0.05 * seed],
                                   "fk/slide-cabinet": [0.0, 0.1, 0.3]}
        # One joint step: drawer-close slower on every seed, the slide cabinet the same.
        curves[("joint-50-50", seed)] = {"mw/drawer-close-v3": [0.0, 0.2 + 0.05 * seed, 0.5],
                                         "fk/slide-cabinet": [0.0, 0.1, 0.3]}
        # The single learners, far below both: no part of the control.
        curves[("single-mw", seed)] = {"mw/drawer-close-v3": [0.0, 0.0, 0.0]}
    rows = findings(*_sel(curves), TASKS, CLAIMS + CONTROLS)
    control = [r for r in rows if r.treated == "joint-50-50"]
    assert {r.baseline for r in control} == {"50-50"}
    both, = (r for r in control if r.metric == "success AUC" and len(r.tasks) == 2)
    dc, = (r for r in control if r.metric == "success AUC" and r.tasks == ["mw/drawer-close-v3"])
    sc, = (r for r in control if r.metric == "success AUC" and r.tasks == ["fk/slide-cabinet"])
    assert dc.verdict == "joint-50-50 lower than 50-50" and dc.high < 0
    assert dc.p == pytest.approx(2 / 252) and dc.single_seeds == [0, 1, 2, 3, 4]
    assert dc.difference == pytest.approx((0.7 + 0.1) / 3 - (2.4 - 0.1) / 3, abs=1e-9)
    assert sc.verdict.startswith("equal") and both.difference == pytest.approx(dc.difference / 2)
    # Reach: 50/50 at 90% in epoch 2 on every seed; the joint step never on drawer-close.
    steps, = (r for r in control if r.metric == "env steps to 90% (k)" and r.tasks == ["mw/drawer-close-v3"])
    assert steps.verdict == "no seed of joint-50-50 reached 90% in every task"
    assert f"| joint-50-50 {dc.treated_mean:.3f} (5) | 50-50 {dc.single_mean:.3f} (5) |" in render_md([dc])
    # The paper's claims still measure against the single learners (the kitchen's has no run),
    # never against the control's runs.
    alone = _by(rows, "alignment-alone")
    assert alone.baseline == "single" and alone.verdict == "no finished run of single yet"


def test_a_study_measures_only_the_claims_and_controls_its_procedures_allow():
    keys = lambda name: [p.key for p in get_study(name).procedures]  # noqa: E731
    assert claims_for(keys("table1")) == CLAIMS
    v2 = claims_for(keys("table1-v2"))
    assert v2 == CLAIMS + CONTROLS and CONTROLS[0].treated == "joint-50-50"
    assert claims_for(["single-mw", "single-fk", "high-fk"]) == tuple(
        c for c in CLAIMS if c.treated == "high-fk")


def test_a_run_stopped_once_it_held_keeps_its_first_reach_but_ends_the_areas():
    """A single-domain run that stopped after epoch 2, once drawer-close had held 90%, ends the
    areas' window there; but High FK's first evaluation at 90% in epoch 3 still counts, since
    every compared run is complete. While High FK still trains, its last epoch ends both."""
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.9, 1.0]} for s in range(3)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.0, 0.5, 0.9, 1.0]} for s in range(3)}
    done = findings(*_sel(curves, completed={"single-mw", "high-fk"}), TASKS)
    area = _by(done, "drawer-close-high-fk")
    steps = _by(done, "drawer-close-high-fk", "env steps to 90% (k)")
    assert area.epochs == 2
    assert steps.epochs == 4 and (steps.treated_mean, steps.single_mean) == (3.0, 1.0)
    assert steps.treated_seeds == [0, 1, 2]
    going = findings(*_sel(curves, completed={"single-mw"}), TASKS)
    assert _by(going, "drawer-close-high-fk", "env steps to 90% (k)").epochs == 4
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.0, 0.5]} for s in range(3)}
    cut = _by(findings(*_sel(curves, completed={"single-mw"}), TASKS),
              "drawer-close-high-fk", "env steps to 90% (k)")
    assert cut.epochs == 2 and cut.verdict == "no seed of high-fk reached 90% in every task"


def test_above_90_percent_a_run_that_stopped_once_it_held_90_is_read_as_still_training():
    """Single stopped after epoch 2, holding 0.9 and 0.95: at a threshold of 1.0 it had not had
    its chance, so its last epoch ends the steps' window (High FK's reach at epoch 4 does not
    count against it), and the selection's warning says so; at 90% nothing changes."""
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.9, 0.95]} for s in range(3)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.0, 0.5, 0.9, 1.0]} for s in range(3)}
    sel, procs = _sel(curves, completed={"high-fk"}, held={"single-mw"})
    top = next(r for r in findings(sel, procs, TASKS, threshold=1.0)
               if r.claim.startswith("drawer-close") and r.metric == "env steps to 100% (k)")
    assert top.epochs == 2 and top.verdict == "no seed of high-fk reached 100% in every task"
    at90 = _by(findings(sel, procs, TASKS), "drawer-close-high-fk", "env steps to 90% (k)")
    assert at90.epochs == 4 and (at90.treated_mean, at90.single_mean) == (3.0, 1.0)


def test_two_runs_of_one_seed_on_one_task_are_refused_not_merged():
    curves = {("single-mw", 0): {"mw/drawer-close-v3": [0.9, 1.0]},
              ("high-fk", 0): {"mw/drawer-close-v3": [0.9, 1.0]},
              ("high-fk", 1): {"mw/drawer-close-v3": [0.5, 1.0]}}
    sel, procs = _sel(curves, completed={"single-mw", "high-fk"})
    findings(sel, procs, TASKS)  # one run per seed: fine
    # A second run of seed 0 (another configuration mapped to the same procedure).
    extra = sel.frame[sel.frame["run_id"] == "high-fk-0"].assign(run_id="high-fk-0b", success_rate=0.0)
    sel.frame = pd.concat([sel.frame, extra], ignore_index=True)
    with pytest.raises(SalctlError, match=r"runs high-fk-0, high-fk-0b are both seed 0 of "
                                          r"mw/drawer-close-v3 on one side"):
        findings(sel, {**procs, "high-fk-0b": "high-fk"}, TASKS)


def test_a_score_that_is_not_finite_gets_no_test_and_no_nan_in_the_json():
    curves = {("single-mw", s): {"mw/drawer-close-v3": [0.2 * s, 0.5]} for s in range(3)}
    curves |= {("high-fk", s): {"mw/drawer-close-v3": [0.5, 0.9 - 0.1 * s]} for s in range(3)}
    sel, procs = _sel(curves, completed={"single-mw", "high-fk"})
    sel.frame.loc[sel.frame["run_id"] == "high-fk-1", "mean_return"] = float("nan")
    row = _by(findings(sel, procs, TASKS), "drawer-close-high-fk", "return AUC")
    assert row.verdict == NOT_FINITE and row.p is None and row.treated_mean is None
    assert row.difference is None and row.single_mean is not None
    json.dumps(to_dicts([row]), allow_nan=False)
    # The success area of the same runs is finite and tested as before.
    assert _by(findings(sel, procs, TASKS), "drawer-close-high-fk").p is not None
