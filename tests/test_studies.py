"""`salctl study`: the paper's studies by name, their grids, the paper's values and reports."""

from __future__ import annotations

import contextlib
import json
import re
from pathlib import Path

import pytest

from salctl import studies
from salctl.db import ResultsDB
from salctl.presets import PRESETS
from salctl.reports.study import StudyTable, long_form, paper_tables, render_md

PAPER_TEXT = Path(__file__).parent / "data" / "paper_tables_4_5.txt"
"""The lines of the paper's Tables 4 and 5 as its text prints them (appendix H)."""


def _paper_text_tables() -> list[list[tuple[str, list[float]]]]:
    tables, rows = [], None
    for line in PAPER_TEXT.read_text().splitlines():
        cells = line.split("\t")
        if "Task" in cells[0]:
            rows = []
            tables.append(rows)
            continue
        rows.append((cells[0], [float(c) for c in cells[1:]]))
    return tables


def test_package_values_are_the_papers_text():
    columns, tables = paper_tables()
    assert list(columns.values()) == ["Single domain", "FK&MW(50/50)", "High FK", "High MW"]
    for text, name in zip(_paper_text_tables(), ("table4", "table5"), strict=True):
        table = tables[name]
        *body, (total_name, total) = text
        assert total_name == "Total Network Updates"
        assert [r.paper for r in table.rows] == [n for n, _ in body]  # the paper's order
        for row, (_, values) in zip(table.rows, body, strict=True):
            assert [row.values[c] for c in columns] == values, row.paper
        assert [table.total[c] for c in columns] == total


def test_rows_name_every_task_of_their_domain_once_and_cross_the_hinge_cabinets():
    from salctl.envs.registry import DOMAINS

    _, tables = paper_tables()
    for table in tables.values():
        keys = [r.task for r in table.rows]
        assert sorted(keys) == sorted(f"{table.domain}/{t}" for t in DOMAINS[table.domain].tasks)
    by_name = {r.paper: r.task for r in tables["table5"].rows}
    assert by_name["Top Left Hinge Cabinet"] == "fk/right-hinge-cabinet"  # the one in reach
    assert by_name["Top Right Hinge Cabinet"] == "fk/left-hinge-cabinet"


def test_the_paper_preset_reaches_every_value_of_tables_4_and_5():
    # Single-domain and 50/50 values are 3-seed means of whole epochs of 50,000 gradient steps
    # at 128 samples per task: multiples of 6.4M / 3 (docs/protocol.md, "The paper's grid").
    from salctl.ratio import batch_counts

    t, batch = PRESETS["paper"].train, PRESETS["paper"].sac.batch_size
    epoch = t.steps_per_epoch * t.updates_per_step * batch / 10 / 1e6
    assert epoch == pytest.approx(6.4)
    _, tables = paper_tables()
    for table in tables.values():
        for row in table.rows:
            for col in ("single", "50-50"):
                k = row.values[col] / (epoch / 3)
                assert abs(k - round(k)) < 0.05 and round(k) <= 3 * t.epochs, (row.paper, col)
            # Under a ratio the task's samples per step move; the run's whole count still
            # exceeds every value the paper prints for it.
            for col in ("high-fk", "high-mw"):
                total = sum(
                    t.steps_per_epoch * batch_counts(batch, col, {"mw": 10, "fk": 10},
                                                     (e + 0.5) / t.epochs, t.ratio_ramp)[table.domain][0]
                    for e in range(t.epochs)
                ) / 1e6
                assert row.values[col] <= total, (row.paper, col, total)


def test_studies_are_the_papers_grids():
    s = studies.STUDIES
    assert list(s) == ["fig2", "fig3", "fig6", "table1", "table1-v2", "fig7", "kitchen"]
    assert [p.arch for p in s["fig2"].procedures] == ["sal", "pad-heads", "pad-max", "trans-max"]
    assert {p.alignment for p in s["fig2"].procedures} == {"unique"}
    assert [p.alignment for p in s["fig3"].procedures] == ["random-0", "random-1", "manual"]
    assert s["fig3"].seeds == 3
    assert [p.alignment for p in s["fig6"].procedures] == ["random-2", "random-3", "random-4"]
    t1 = s["table1"].procedures
    assert [(p.arch, p.alignment, p.ratio, p.domains) for p in t1] == [
        ("single", "unique", "50-50", ("mw",)), ("single", "unique", "50-50", ("fk",)),
        ("sal", "manual", "50-50", ("mw", "fk")), ("sal", "manual", "high-fk", ("mw", "fk")),
        ("sal", "manual", "high-mw", ("mw", "fk")),
    ]
    assert all(p.ratio == "50-50" for name in ("fig2", "fig3", "fig6") for p in s[name].procedures)
    # The second table1: the first's five on tasks of its own, and the joint-step control.
    v2 = s["table1-v2"].procedures
    assert [(p.arch, p.alignment, p.ratio, p.domains) for p in v2[:5]] == [
        (p.arch, p.alignment, p.ratio, p.domains) for p in t1]
    assert [p.tasks for p in v2[:2]] == [("mw/drawer-close-v3", "mw/reach-v3"),
                                         ("fk/slide-cabinet", "fk/light-switch")]
    assert all(p.tasks == studies.V2_TASKS for p in v2[2:])
    joint = v2[5]
    assert (joint.arch, joint.alignment, joint.ratio) == ("sal", "manual", "50-50")
    assert joint.config == {"sac": {"actor_update": "joint"}}


def test_the_second_table1_differs_from_its_50_50_only_in_the_joint_step():
    study, cpu = studies.get_study("table1-v2"), studies.get_scale("cpu")
    configs = studies.procedure_configs(study, cpu)
    assert len({studies.procedure_hash(c) for c in configs.values()}) == 6
    sal, joint = configs["50-50"], configs["joint-50-50"]
    assert sal["sac"]["actor_update"] == "per-domain" and joint["sac"]["actor_update"] == "joint"
    joint["sac"]["actor_update"] = "per-domain"
    assert joint == sal
    assert sal["sac"]["batch_size"] == 256 and sal["train"]["epochs"] == 12
    assert sal["train"]["ratio_ramp_steps"] == 2_000_000 and sal["train"]["stop_after_held"] == 2


@pytest.mark.parametrize("scale", ["mini", "cpu", "paper"])
def test_a_written_spec_is_the_sweep_the_study_runs(tmp_path, scale):
    from salctl import sweep as sw

    study, sc = studies.get_study("table1"), studies.get_scale(scale)
    path = tmp_path / "spec.yaml"
    path.write_text(studies.spec_yaml(study, sc, 2))
    plans = sw.plan(sw.read_spec(path), str(path), "cpu", allow_oversize=True)
    expected = [p.config.config_hash() for proc in study.procedures
                for p in studies.plan_procedure(study, sc, proc, [0, 1])]
    assert [p.config.config_hash() for p in plans] == expected
    singles = [p for p in plans if p.config.arch == "single"]
    assert {d.name for p in singles for d in p.domains} == {"mw", "fk"}
    assert all(len(p.domains) == 1 for p in singles)
    if scale == "paper":
        assert all(len(p.task_keys) == (10 if p.config.arch == "single" else 20) for p in plans)
        assert all(p.config.preset == "paper" for p in plans)


def test_sweep_specs_with_grids_refuse_bad_grids(tmp_path, cli):
    bad = {
        "grids: []\n": "grids must be a list of mappings",
        "seed: 0\ngrids: [{arch: sal, colour: red}]\n": "grids[0]: unknown key 'colour'",
        "config: {preset: nope}\n": "unknown preset 'nope'",
        "config: {preset: mini, train: {epochs: many}}\n": "train.epochs must be a int",
    }
    for text, message in bad.items():
        path = tmp_path / "s.yaml"
        path.write_text(text)
        res = cli("sweep", str(path), "--db", str(tmp_path / "r.db"))
        assert res.code == 2 and message in res.err, (text, res.err)
        assert res.err.count("\n") == 1
    assert not (tmp_path / "r.db").exists()


def test_bad_study_input_is_one_line_and_writes_nothing(cli, tmp_path):
    out = tmp_path / "spec.yaml"
    cases = [
        (("plan", "fig9"), "unknown study 'fig9'; valid studies: fig2, fig3, fig6, table1, table1-v2, fig7, kitchen"),
        (("plan", "table1", "--scale", "huge"), "unknown scale 'huge'; valid scales: mini, cpu, paper"),
        (("plan", "table1", "--seeds", "0"), "--seeds must be at least 1"),
        (("run", "table1", "--scale", "mini", "--seeds", "-1"), "--seeds must be at least 1"),
        (("report", "fig9"), "unknown study 'fig9'"),
        (("report", "table1", "--db", str(tmp_path / "none.db")), "no database"),
    ]
    for args, message in cases:
        res = cli("study", *args, "--out" if args[0] == "plan" else "--db",
                  str(out) if args[0] == "plan" else str(tmp_path / "r.db"))
        assert res.code == 2 and message in res.err, (args, res.err)
        assert res.err.count("\n") == 1
    assert not out.exists() and not (tmp_path / "r.db").exists()


def test_status_counts_the_planned_runs_not_the_rows_found(cli, tmp_path, monkeypatch):
    from salctl.launch import create_run
    from salctl.status import RunStatus

    study, scale = studies.get_study("table1"), studies.get_scale("mini")
    proc = study.procedures[2]
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:  # one cell of the 5 procedures x 3 seeds, completed
        (plan,) = studies.plan_procedure(study, scale, proc, [1], "cpu")
        run_id = create_run(store, plan, tmp_path / "runs")
        store.finish_run(run_id, RunStatus.COMPLETED)
    monkeypatch.setenv("COLUMNS", "200")
    res = cli("study", "status", "table1", "--db", db)
    assert res.code == 0, res.err
    assert "1/15 runs completed (5 procedures x 3 seed(s)); 14 not created" in res.out
    assert res.out.count("not created") == 14 + 1
    got = json.loads(cli("study", "status", "table1", "--db", db, "--json").out)
    assert (got["planned"], got["completed"], got["not_created"]) == (15, 1, 14)
    cell = next(p for p in got["procedures"] if p["procedure"] == proc.key)
    assert [r["seed"] for r in cell["runs"]] == [1] and cell["missing_seeds"] == [0, 2]
    # Completed before its last epoch: what train.stop_after_held does, and status says so.
    assert cell["runs"][0]["held"] and "0/2, held" in res.out and "\nheld: completed before" in res.out
    # No epoch recorded anywhere: what is left cannot be timed, and status says so.
    assert got["left"] == {"run_hours": 0.0, "runs": 0, "runs_not_counted": 14}
    assert "left: 14 run(s) not counted, of procedures with no epoch on their tasks yet" in res.out
    res = cli("study", "status", "table1", "--db", db, "--seeds", "2")
    assert "1/10 runs completed (5 procedures x 2 seed(s)); 9 not created" in res.out


def test_time_left_is_each_unfinished_runs_epochs_at_its_own_or_its_tasks_pace():
    def run(rid, status, done, planned=4):
        return {"run_id": rid, "status": status, "epochs_done": done, "epochs_planned": planned}

    rows = [
        # Single: one run complete (not counted), one at epoch 1 of 4 at 100 s an epoch.
        {"procedure": "single", "runs": [run("a", "completed", 4), run("b", "running", 1)],
         "missing_seeds": [2]},
        # SAL: a run pending; its procedure has no epoch, but High FK trains the same tasks.
        {"procedure": "sal", "runs": [run("c", "pending", 0)], "missing_seeds": []},
        {"procedure": "high-fk", "runs": [run("d", "running", 2)], "missing_seeds": []},
        # Fetch: no epoch on its tasks anywhere: not counted.
        {"procedure": "fetch", "runs": [], "missing_seeds": [0, 1]},
    ]
    walls = {"a": [10.0, 30.0, 20.0, 20.0], "b": [100.0], "d": [300.0, 100.0]}
    tasks = {"single": ("mw/a",), "sal": ("mw/a", "fk/b"), "high-fk": ("mw/a", "fk/b"),
             "fetch": ("fetch/c",)}
    left = studies.time_left(rows, walls, tasks, 4)
    # b: 3 x 100; single seed 2: 4 x its procedure's mean (180 / 5 = 36); c: 4 x 200; d: 2 x 200.
    assert (left.seconds, left.runs, left.unknown) == (3 * 100 + 4 * 36 + 4 * 200 + 2 * 200, 4, 2)
    # Planned epochs not known: the runs not created are not counted.
    assert studies.time_left(rows, walls, tasks, None).unknown == 3


def test_ranking_puts_the_first_learner_first_and_never_learned_last():
    t = StudyTable("t", "", [("Door Open", "mw/a")], ["S", "E", "H"], ["single", "50-50", "high-fk"])
    t.ours = {("mw/a", "S"): (3.0, 2, 2), ("mw/a", "E"): (0.0, 2, 0), ("mw/a", "H"): (1.0, 2, 1)}
    t.paper = {("mw/a", "S"): 32.0, ("mw/a", "E"): 168.5, ("mw/a", "H"): 46.9}
    assert t.ranking("mw/a", paper=False) == ["H", "S"]
    assert t.ranking("mw/a", paper=True) == ["S", "H", "E"]
    assert not t.agrees("mw/a")
    t.ours["mw/a", "H"] = (40.0, 2, 1)
    assert t.agrees("mw/a")


def test_procedures_that_reach_the_threshold_at_the_same_evaluation_tie_for_first():
    """E's label sorts before S's: a tie must name both, in the study's order, and say the
    paper's first (S) only shares our first place."""
    t = StudyTable("t", "", [("Door Open", "mw/a")], ["S", "E", "H"], ["single", "50-50", "high-fk"])
    t.ours = {("mw/a", "S"): (2.43, 3, 3), ("mw/a", "E"): (2.43, 2, 2), ("mw/a", "H"): (4.0, 2, 1)}
    t.steps = {("mw/a", "S"): 20.0, ("mw/a", "E"): 20.0, ("mw/a", "H"): 20.0}
    t.paper = {("mw/a", "S"): 32.0, ("mw/a", "E"): 168.5, ("mw/a", "H"): 46.9}
    assert t.firsts("mw/a", paper=False) == ["S", "E"]
    assert t.firsts("mw/a", paper=False, env_steps=True) == ["S", "E", "H"]
    assert t.firsts("mw/a", paper=True) == ["S"]
    assert t.agreement("mw/a") == "tied" and not t.agrees("mw/a")
    md = render_md([t])
    assert "| S = E | S = E = H | S | tied |" in md and "| 0/1 (1 tied) |" in md
    (row,) = [r for r in long_form([t]) if r["procedure"] == "H"]
    assert row["first_ours"] == ["S", "E"] and row["as_paper"] == "tied"
    # The paper's first ahead alone: yes; behind a tie it is not part of: no.
    t.ours["mw/a", "E"] = (2.5, 2, 2)
    assert t.agreement("mw/a") == "yes"
    t.ours["mw/a", "S"], t.ours["mw/a", "H"] = (3.0, 3, 3), (2.5, 2, 1)
    assert t.firsts("mw/a", paper=False) == ["E", "H"] and t.agreement("mw/a") == "no"
    # A control of ours (no paper column) ranks in neither order, however fast; nor does a
    # procedure of the paper's with no run of the task yet, in the paper's.
    c = StudyTable("t", "", [("Door Open", "mw/a")], ["S", "E", "H", "J"], ["single", "50-50", "high-fk", None])
    c.ours = {("mw/a", "S"): (3.0, 3, 3), ("mw/a", "E"): (2.0, 3, 3), ("mw/a", "H"): (None, 0, 0),
              ("mw/a", "J"): (1.0, 3, 3)}
    c.paper = {("mw/a", "S"): 32.0, ("mw/a", "E"): 168.5, ("mw/a", "H"): 2.4}
    assert c.firsts("mw/a", paper=False) == ["E"] and c.firsts("mw/a", paper=True) == ["S"]
    assert c.agreement("mw/a") == "no"
    c.ours["mw/a", "E"] = (4.0, 3, 3)
    assert c.agreement("mw/a") == "yes"
    # Neither side learned it: they agree.
    t.ours = {k: (0.0, 2, 0) for k in t.ours}
    t.paper = {}
    assert t.firsts("mw/a", paper=False) == [] and t.agreement("mw/a") == "yes"


def test_a_mean_over_the_tasks_every_procedure_reached_cannot_reward_learning_less():
    """H learns only mw/a, and fast; S learns both. The paper's sum adds 0 for H's mw/b and so
    makes H look faster; the mean over the tasks both reached compares mw/a alone."""
    from salctl.reports.study import render_md

    t = StudyTable("t", "", [("Door Open", "mw/a"), ("Reach", "mw/b")], ["S", "H", "J"],
                   ["single", "high-fk", None])
    t.ours = {("mw/a", "S"): (3.0, 2, 2), ("mw/a", "H"): (1.0, 2, 1), ("mw/a", "J"): (None, 0, 0),
              ("mw/b", "S"): (5.0, 2, 1), ("mw/b", "H"): (0.0, 2, 0), ("mw/b", "J"): (None, 0, 0)}
    t.steps = {("mw/a", "S"): 30.0, ("mw/a", "H"): 10.0, ("mw/b", "S"): 50.0}
    t.paper = {("mw/a", "S"): 6.0, ("mw/a", "H"): 2.0, ("mw/b", "S"): 10.0, ("mw/b", "H"): 12.0}
    assert t.common() == ["mw/a"]  # J has no run yet: not one of "every procedure"
    md = render_md([t])
    # J has no run: no sum, not a 0 that reads as fastest.
    assert "| total, the paper's sum (2 tasks) |  | 8.0 | 16.0 | 1.0 | 14.0 | - |" in md
    assert ("| mean over the tasks every procedure with a run (2 of 3) reached (1 of 2) |  | 3.0 / 30k "
            "| 6.0 | 1.0 / 10k | 2.0 | - |") in md
    t.ours["mw/b", "H"] = (4.0, 2, 1)
    t.steps["mw/b", "H"] = 40.0
    assert t.common() == ["mw/a", "mw/b"]
    assert "reached (2 of 2) |  | 4.0 / 40k | 8.0 | 2.5 / 25k | 7.0 |" in render_md([t])
    t.ours["mw/a", "J"], t.ours["mw/b", "J"] = (2.0, 1, 1), (2.0, 1, 1)
    t.steps["mw/a", "J"] = t.steps["mw/b", "J"] = 20.0
    assert "| mean over the tasks every procedure reached (2 of 2) |" in render_md([t])
    t.ours["mw/a", "H"] = (0.0, 2, 0)
    t.ours["mw/b", "H"] = (0.0, 2, 0)
    assert t.common() == [] and "every procedure reached" not in render_md([t])


def test_the_reachable_threshold_is_the_weakest_cells_best_seed():
    from salctl.reports.study import render_peaks

    t = StudyTable("t", "", [("Door Open", "mw/a"), ("Reach", "mw/b")], ["S", "H"], ["single", "high-fk"])
    assert t.reachable() == (0.0, None)
    t.peaks = {("mw/a", "S"): [1.0, 0.4], ("mw/a", "H"): [0.6, 0.9],
               ("mw/b", "S"): [0.2, 0.7, 0.5], ("mw/b", "H"): []}  # H never evaluated mw/b
    assert t.reachable() == (0.7, ("mw/b", "S"))
    md = render_peaks(t)
    assert "| `mw/b` | 0.2, 0.7, 0.5 | - |" in md
    assert md.rstrip().endswith("0.7 (`mw/b` under S).")
    # A study still running says the threshold holds for the cells trained so far.
    assert "every trained cell (3 of 4) reaches on at least one seed: 0.7" in md
    t.peaks[("mw/b", "H")] = [0.8]
    assert "Highest threshold every cell reaches on at least one seed: 0.7" in render_peaks(t)
    # A cell that never succeeded: said in words, not as a threshold of 0.0.
    t.peaks[("mw/b", "H")] = [0.0, 0.0]
    assert render_peaks(t).rstrip().endswith(
        "`mw/b` under H never succeeded on any seed, so no threshold above 0 is reached by every cell.")


def test_each_cells_seeds_are_listed_with_their_env_steps_or_never():
    from salctl.reports.study import render_per_seed

    t = StudyTable("t", "", [("Door Open", "mw/a"), ("Reach", "mw/b")], ["S", "H"], ["single", "high-fk"],
                   threshold=0.8)
    t.per_seed = {("mw/a", "S"): [(0, 2.4, 20.0), (2, None, None)], ("mw/a", "H"): [(1, 0.5, 1050.0)]}
    md = render_per_seed(t)
    assert "first evaluation at 80%, per seed (t;" in md
    assert "| `mw/a` | 0: 20k, 2: never | 1: 1,050k |" in md
    assert "| `mw/b` | - | - |" in md  # no run of the task


@pytest.mark.slow
def test_mini_table1_study_runs_once_and_reports_beside_the_paper(cli, tmp_path):
    db = str(tmp_path / "r.db")
    args = ("--scale", "mini", "--seeds", "1", "--db", db)
    res = cli("study", "run", "table1", *args, "--workers", "2", "--device", "cpu", "--json")
    assert res.code == 0, res.err
    assert len(json.loads(res.out)) == 5 and "5 runs (5 new)" in res.err
    # Idempotent: nothing new, nothing to run; the written spec is the same sweep.
    res = cli("study", "run", "table1", *args, "--json")
    assert res.code == 0 and "5 runs (0 new), 0 to run" in res.err
    spec = tmp_path / "spec.yaml"
    studies_spec = studies.spec_yaml(studies.get_study("table1"), studies.get_scale("mini"), 1)
    spec.write_text(studies_spec)
    res = cli("sweep", str(spec), "--db", db, "--json")
    assert res.code == 0 and "5 runs (0 new)" in res.err

    res = cli("study", "status", "table1", "--db", db, "--json")
    status = json.loads(res.out)
    assert status["scale"] == "mini"
    assert [len(p["runs"]) for p in status["procedures"]] == [1] * 5
    assert all(r["status"] == "completed" for p in status["procedures"] for r in p["runs"])

    res = cli("study", "report", "table1", "--db", db, "--out", str(tmp_path / "rep"), "--json")
    assert res.code == 0, res.err
    rows = rows_json = json.loads(res.out)
    _, paper = paper_tables()
    values = {r.task: r.values for t in paper.values() for r in t.rows}
    columns = {"Single domain": "single", "FK&MW(50/50)": "50-50", "High FK": "high-fk",
               "High MW": "high-mw"}
    assert {r["table"] for r in rows} == {"table1", "table4", "table5"}
    for r in rows:
        assert r["paper_value"] == values[r["task"]][columns[r["procedure"]]]
        assert r["seeds"] == 1 and r["value"] is not None
        # Both measures: env steps wherever the seed reached the threshold.
        assert (r["env_steps_k"] is None) == (r["seeds_reached"] == 0)
        assert set(r["first_ours_env_steps"]) <= set(columns) and r["as_paper"] in ("yes", "tied", "no")
        assert len(r["peak_success"]) == 1 and 0.0 <= r["peak_success"][0] <= 1.0
        # The cell's mean is over the seeds it lists that reached the threshold.
        (seed,) = r["per_seed"]
        assert seed["seed"] == 0 and (seed["env_steps_k"] is None) == (r["seeds_reached"] == 0)
        assert seed["env_steps_k"] == r["env_steps_k"] and (seed["value"] or 0.0) == r["value"]
    assert {r["paper_task"] for r in rows if r["table"] == "table5"} == {"Slide Cabinet"}
    md = (tmp_path / "rep" / "table4.md").read_text()
    assert re.search(r"\| Drawer Close \| `mw/drawer-close-v3` \| (-|[\d.]+ / [\d.]+k) \(\d/1\) \| 6\.4 \|", md)
    assert "success >= 90%, then thousands of its env steps (" in md and "where the paper's are at 90%" not in md
    # At another threshold every table's title says ours are not at the paper's 90%.
    res = cli("study", "report", "table1", "--db", db, "--out", str(tmp_path / "rep-half"),
              "--threshold", "0.5")
    assert res.code == 0, res.err
    titles = [line for line in res.out.splitlines() if line.startswith("### table")]
    assert len(titles) == 3 and all("success >= 50%, then thousands of its env steps (" in t and "ours at 50% where the paper's are "
                                    "at 90%" in t for t in titles)
    # Success and return curves of every procedure, and the findings (one seed: no interval).
    for name in ("curves_mw", "curves_fk", "returns_mw", "returns_fk", "returns_all", "tasks"):
        assert (tmp_path / "rep" / f"{name}.png").stat().st_size > 0
    found = json.loads((tmp_path / "rep" / "findings.json").read_text())
    # Each Markdown file says what its columns mean, for a reader who opens it alone.
    for name, title in (("findings.md", "# Findings: "), ("compare.md", "# Each procedure against")):
        text = (tmp_path / "rep" / name).read_text()
        assert text.startswith(title) and "exact two-sided permutation p-value" in text
        assert "`env steps to 90% (k)`" in text and "\n\n| " in text
    # Recomputed from the database by other code (bench/recheck.py): the same values.
    import subprocess
    import sys

    check = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "bench" / "recheck.py"),
                            db, str(tmp_path / "rep")], capture_output=True, text=True)
    assert check.returncode == 0 and check.stdout.endswith(" differ\n") and "differs:" not in check.stdout, check.stdout
    assert " per-task comparisons, " in check.stdout
    # A per-task comparison altered in the report is named.
    per_task_path = tmp_path / "rep" / "compare.json"
    altered = json.loads(per_task_path.read_text())
    altered[0]["mean"] += 0.5
    per_task_path.write_text(json.dumps(altered))
    check = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "bench" / "recheck.py"),
                            db, str(tmp_path / "rep")], capture_output=True, text=True)
    assert check.returncode == 1 and check.stdout.count("differs:") == 1, check.stdout
    assert f"differs: {altered[0]['task']} | {altered[0]['procedure']} | {altered[0]['metric']} | mean:" in check.stdout
    per_task_path.write_text(json.dumps([{**altered[0], "mean": altered[0]["mean"] - 0.5}, *altered[1:]]))
    assert len(found) == 16  # 4 claims by success area, return area, samples and env steps to 90%
    assert all(f["verdict"] == "too few seeds for an interval" or f["verdict"].startswith("no seed of ")
               for f in found)
    # Each task by itself too: the three SAL procedures against single, by both metrics.
    per_task = json.loads((tmp_path / "rep" / "compare.json").read_text())
    assert {r["procedure"] for r in per_task} == {"FK&MW(50/50)", "High FK", "High MW"}
    areas = [r for r in per_task if "AUC" in r["metric"]]
    assert len(areas) == 3 * 2 * len({r["task"] for r in per_task})
    assert {r["metric"] for r in per_task} - {r["metric"] for r in areas} <= {"samples to 90% (M)"}

    # One cell again, alone, in another database: the same run, the same records. With the
    # study's threads per run (--workers 2 on 2 cores: one each): another thread count sums
    # some products in another order, which moves results in their eighth digit.
    other = str(tmp_path / "cell.db")
    res = cli("study", "run", "table1", "--scale", "mini", "--procedure", "high-fk", "--seed", "0",
              "--db", other, "--device", "cpu", "--workers", "2", "--json")
    assert res.code == 0, res.err
    cell = json.loads(res.out)
    assert len(cell) == 1 and "1 runs (1 new)" in res.err
    first = next(r for p in status["procedures"] if p["procedure"] == "high-fk" for r in p["runs"])
    def rows(path: str, run_id: str) -> list[dict]:
        with ResultsDB(path) as store:
            return [{k: v for k, v in e.items() if k != "wall_time_s"} for e in store.run_epochs(run_id)]

    assert rows(other, cell[0]["run_id"]) == rows(db, first["run_id"])
    with ResultsDB(db) as store:  # a cell's peak is its run's best evaluation
        best = max(e["tasks"]["mw/drawer-close-v3"]["success_rate"]
                   for e in store.run_epochs(first["run_id"]))
    assert next(r["peak_success"] for r in rows_json if r["table"] == "table4"
                and r["procedure"] == "High FK" and r["task"] == "mw/drawer-close-v3") == [best]

    # Figure 7 is table1's SAL run at 50/50: the same database draws it.
    res = cli("study", "report", "fig7", "--db", db, "--out", str(tmp_path / "t"),
              "--perplexity", "4", "--json")
    assert res.code == 0, res.err
    assert any(p.endswith(".png") for p in json.loads(res.out))

    # Every run records the code that trained it; a study trained by two versions says so.
    import sqlite3

    from salctl.launch import code_identity

    with ResultsDB(db) as store:
        recorded = store.get_run(first["run_id"])["versions"]
    assert recorded["salctl_source"] == code_identity()["salctl_source"]
    assert len(recorded["salctl_source"]) == 16
    report = ("study", "report", "table1", "--db", db, "--out", str(tmp_path / "again"))
    assert "versions of salctl's code" not in cli(*report).err
    with contextlib.closing(sqlite3.connect(db)) as conn, conn:
        conn.execute("UPDATE runs SET versions_json = ? WHERE run_id = ?",
                     (json.dumps({**recorded, "salctl_source": "0" * 16, "salctl_commit": "abc"}),
                      first["run_id"]))
    res = cli(*report)
    assert res.code == 0 and "trained by 2 versions of salctl's code" in res.err
    assert "abc: 1 run(s)" in res.err

    # The same study at another scale in the same database: the report asks which.
    from salctl.launch import create_run

    with ResultsDB(db) as store:
        proc = studies.get_study("table1").procedures[0]
        create_run(store, studies.plan_procedure(studies.get_study("table1"), studies.get_scale("cpu"), proc, [0])[0],
                   tmp_path / "runs")
    res = cli("study", "report", "table1", "--db", db)
    assert res.code == 2 and "at scales mini, cpu; pass --scale" in res.err
    res = cli("study", "report", "table1", "--db", db, "--scale", "mini", "--out", str(tmp_path / "r2"))
    assert res.code == 0 and "Drawer Close" in res.out


def test_the_study_help_names_every_study():
    """The help is written out (the CLI does not import the study table to show it), so it must
    follow the table."""
    from salctl.cli.study import NAME_ARG, app
    from salctl.studies import STUDIES

    for name in STUDIES:
        assert name in NAME_ARG.help and name in app.info.help, name


def test_study_list_fits_80_columns_with_every_procedure_key_at_a_line_start(cli, monkeypatch):
    from salctl.studies import STUDIES

    monkeypatch.setenv("COLUMNS", "80")
    res = cli("study", "list")
    assert res.code == 0, res.err
    lines = res.out.splitlines()
    assert max(map(len, lines)) <= 80 and not any(ln != ln.rstrip() for ln in lines)
    for s in STUDIES.values():
        keys = [ln.split()[0] for ln in lines if ln.startswith(" " * 8 + ln.strip()[:1])]
        assert all(p.key in keys for p in s.procedures), s.name
    text = " ".join(res.out.split())  # folded, nothing lost
    assert "single / unique / 50-50 (fk/right-hinge-cabinet only)" in text


class _Store:
    """`runs_by_scale`'s view of a database: run summaries and each run's stored config."""

    def __init__(self, configs: dict[str, dict]):
        self.configs = configs

    def list_runs(self):
        return [{"run_id": r} for r in self.configs]

    def get_run(self, run_id):
        return {"run_id": run_id, "config": self.configs[run_id]}


def test_a_study_is_its_older_runs_until_runs_of_todays_configuration_replace_them():
    """Runs stored before a field existed belong to the study they were run for; but
    `study run` never resumes them and trains today's configuration as new runs, so once one
    of those exists status and report read today's runs alone, and say which are set aside."""
    import copy

    study = studies.get_study("table1")
    today = studies.procedure_configs(study, studies.SCALES["mini"])
    old = {}
    for key, cfg in today.items():
        stored = copy.deepcopy(cfg)
        del stored["reward_versions"], stored["train"]["ratio_ramp_steps"]
        old[f"old-{key}"] = stored
    aside: dict = {}
    found = studies.runs_by_scale(_Store(old), study, aside)
    assert list(found) == ["mini"] and not aside
    assert {k: [r["run_id"] for r in v] for k, v in found["mini"].items()} == {
        k: [f"old-{k}"] for k in today}
    # A run of today's configuration (High FK, seed 1): the study is today's runs now.
    new = {**old, "new-high-fk": {**today["high-fk"], "seed": 1}}
    found = studies.runs_by_scale(_Store(new), study, aside)
    assert {k: [r["run_id"] for r in v] for k, v in found["mini"].items()} == {
        k: (["new-high-fk"] if k == "high-fk" else []) for k in today}
    assert sorted(r["run_id"] for r in aside["mini"]) == sorted(old)
    # A run that stores a field with another value never belongs.
    other = {"x": {**today["high-fk"], "reward_versions": {"fk": "1"}}}
    assert studies.runs_by_scale(_Store(other), study) == {}


@pytest.mark.slow
def test_study_run_says_it_does_not_resume_an_older_run_and_status_then_sets_it_aside(cli, tmp_path):
    import copy

    study = studies.get_study("table1")
    stored = copy.deepcopy(studies.procedure_configs(study, studies.SCALES["mini"])["high-fk"])
    del stored["reward_versions"]  # a run stored before reward versions existed
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        old = store.create_run(stored, alignment_ids={}, run_dir=str(tmp_path / "old"),
                               device="cpu", versions={}, epochs_planned=2)
    res = cli("study", "status", "table1", "--db", db, "--json")
    assert res.code == 0 and "set aside" not in res.err
    (row,) = [p for p in json.loads(res.out)["procedures"] if p["procedure"] == "high-fk"]
    assert [r["run_id"] for r in row["runs"]] == [old]
    cell = ("study", "run", "table1", "--scale", "mini", "--procedure", "high-fk", "--seed", "0",
            "--db", db, "--device", "cpu", "--workers", "1")
    # A dry run says what it would do and leaves the database as it was.
    before = Path(db).read_bytes()
    res = cli(*cell, "--dry-run")
    assert res.code == 0 and "(dry run): 1 run(s): 1 to create, 0 to start or resume, 0 complete" in res.err
    assert Path(db).read_bytes() == before
    fresh = str(tmp_path / "none.db")
    res = cli(*cell[:-6], "--db", fresh, "--dry-run", "--json")
    assert res.code == 0 and [r["would"] for r in json.loads(res.out)] == ["new"]
    assert not Path(fresh).exists()
    res = cli(*cell, "--json")
    assert res.code == 0, res.err
    assert ("note: 1 older run(s) of study table1 at scale mini (stored before reward_versions "
            "existed) are not resumed") in res.err
    res = cli("study", "status", "table1", "--db", db, "--json")
    assert "1 older run(s) of study table1 at scale mini" in res.err and "are set aside" in res.err
    (row,) = [p for p in json.loads(res.out)["procedures"] if p["procedure"] == "high-fk"]
    assert [r["status"] for r in row["runs"]] == ["completed"] and row["runs"][0]["run_id"] != old
    res = cli(*cell, "--dry-run", "--json")
    assert [(r["run_id"], r["would"]) for r in json.loads(res.out)] == [(row["runs"][0]["run_id"], "completed")]
