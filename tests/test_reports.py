"""`salctl report`: exact table values from a database of known curves, the IQM and its
stratified bootstrap, success-curve images, the error paths, and one real `mini` run."""

from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import replace

import numpy as np
import pytest

from salctl.config import RunConfig, config_dict_hash
from salctl.db import ResultsDB
from salctl.presets import PRESETS
from salctl.records import EpochRecord, TaskEpoch
from salctl.reports.stats import iqm, mean, stratified_bootstrap
from salctl.reports.tables import procedure_label

REACH, PUSH, MICRO = "mw/reach-v3", "mw/push-v3", "fk/microwave"

# (arch, alignment, ratio, seed, millions of samples per task per epoch,
#  {task: successes out of 10 at epochs 1, 2, 3})
RUNS = [
    # Single-domain baseline, one run set per domain: one "Single domain" column.
    ("single", "manual", "50-50", 0, 1.0, {REACH: [5, 9, 10], PUSH: [0, 1, 2]}),
    ("single", "manual", "50-50", 1, 1.0, {REACH: [10, 10, 10], PUSH: [0, 1, 2]}),
    ("single", "manual", "50-50", 0, 1.0, {MICRO: [9, 9, 9]}),
    ("single", "manual", "50-50", 1, 1.0, {MICRO: [0, 0, 9]}),
    # SAL 50/50: seed 2 never reaches 0.9 on reach; no seed reaches it on push.
    ("sal", "manual", "50-50", 0, 0.5, {REACH: [9, 9, 9], PUSH: [0, 1, 2], MICRO: [0, 0, 10]}),
    ("sal", "manual", "50-50", 1, 0.5, {REACH: [0, 9, 9], PUSH: [0, 1, 2], MICRO: [0, 0, 9]}),
    ("sal", "manual", "50-50", 2, 0.5, {REACH: [0, 0, 0], PUSH: [0, 1, 2], MICRO: [0, 9, 9]}),
    ("sal", "manual", "high-fk", 0, 1.0, {REACH: [0, 0, 9], PUSH: [9, 9, 9], MICRO: [10, 10, 10]}),
]  # fmt: skip
SD, SAL, HFK = "Single domain", "FK&MW(50/50)", "High FK"


def _add_run(
    store: ResultsDB, arch, alignment, ratio, seed, per_epoch, curves, epochs=3, config=None,
    returns=None,
) -> str:
    """A run with its epochs; ``config`` (a `RunConfig`, or a dict of its fields) supplies the
    stored config's other fields, which is otherwise only arch, alignment, ratio, seed, tasks
    and preset ``mini``; ``returns`` ({task: mean return at epochs 1, 2, ...}) the mean returns,
    otherwise 0."""
    tasks = list(curves)
    cfg = {"arch": arch, "alignment": alignment, "ratio": ratio, "seed": seed, "tasks": tasks,
           "preset": "mini"}  # fmt: skip
    if config is not None:
        base = config.to_dict() if isinstance(config, RunConfig) else dict(config)
        cfg = base | cfg | {"preset": base.get("preset", "mini")}
    run_id = store.create_run(
        cfg, alignment_ids={t: i for i, t in enumerate(tasks)}, run_dir="runs/x", device="cpu",
        versions={}, epochs_planned=3,
    )
    for e in range(1, epochs + 1):
        store.record_epoch(
            run_id,
            EpochRecord(
                epoch=e, env_steps=100 * e * len(tasks), gradient_steps=10 * e, wall_time_s=1.0,
                shares={"mw": 0.5, "fk": 0.5},
                tasks=tuple(
                    TaskEpoch(t, curves[t][e - 1], 10, (returns or {}).get(t, [0.0] * e)[e - 1],
                              100 * e, round(per_epoch * e * 1e6))
                    for t in tasks
                ),
            ),
        )
    store.finish_run(run_id, "completed")
    return run_id


@pytest.fixture
def db(tmp_path) -> str:
    path = str(tmp_path / "results.db")
    with ResultsDB(path) as store:
        for spec in RUNS:
            _add_run(store, *spec)
        # A run that never finished an epoch is left out of every report.
        _add_run(store, "sal", "manual", "50-50", 9, 0.5, {REACH: [9, 9, 9]}, epochs=0)
    return path


def _long(cli, db, *args) -> list[dict]:
    res = cli("report", "tables", "--db", db, "--format", "json", *args)
    assert res.code == 0, res.err
    return json.loads(res.out)


def _index(rows, table):
    return {(r["task"], r["procedure"]): r for r in rows if r["table"] == table}


# -- labels ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "arch, alignment, ratio, show, label",
    [
        ("single", "manual", "50-50", False, "Single domain"),
        ("sal", "unique", "50-50", False, "FK&MW(50/50)"),
        ("sal", "manual", "50-50", True, "FK&MW(50/50) (MTA)"),
        ("sal", "manual", "high-fk", False, "High FK"),
        ("sal", "random-2", "high-mw", True, "High MW (random-2)"),
        ("pad-max", "unique", "50-50", False, "pad-max / unique / 50-50"),
        ("trans-max", "alignments/mine.yaml", "high-mw", False, "trans-max / mine / high-mw"),
    ],
)
def test_procedure_label(arch, alignment, ratio, show, label):
    assert procedure_label(arch, alignment, ratio, show_alignment=show) == label


# -- tables ----------------------------------------------------------------------------------


def test_json_long_form_exact(cli, db):
    rows = _long(cli, db)
    assert {r["table"] for r in rows} == {"table1", "table4", "table5", "success"}
    keys = {"table", "task", "procedure", "config_hash", "arch", "alignment", "ratio", "seeds",
            "seeds_reached", "value"}  # fmt: skip
    for r in rows:
        assert keys <= set(r)
    t4 = _index(rows, "table4")
    got = {k: (r["value"], r["seeds_reached"], r["seeds"]) for k, r in t4.items() if k[0] != "total"}
    assert got == {
        (REACH, SD): (1.5, 2, 2), (PUSH, SD): (0.0, 0, 2),
        (REACH, SAL): (0.75, 2, 3), (PUSH, SAL): (0.0, 0, 3),
        (REACH, HFK): (3.0, 1, 1), (PUSH, HFK): (1.0, 1, 1),
    }  # fmt: skip
    assert t4["total", SD]["value"] == 1.5 and t4["total", SAL]["value"] == 0.75
    # The hash of the config the column's runs share: the stored one without seed and tasks.
    hfk_hash = config_dict_hash({"arch": "sal", "alignment": "manual", "ratio": "high-fk",
                                 "preset": "mini"})  # fmt: skip
    assert t4["total", HFK] | {} == {
        "table": "table4", "task": "total", "procedure": HFK, "config_hash": hfk_hash,
        "arch": "sal", "alignment": "manual", "ratio": "high-fk", "seeds": 1,
        "seeds_reached": None, "value": 4.0, "tasks": 2, "tasks_reached": 2, "shared_settings": "",
        # The paper's sum adds 0 for a task never reached; the mean over the tasks every
        # column reached cannot reward learning less.
        "common_tasks": [REACH], "common_mean": 3.0, "common_mean_env_steps_k": 0.3,
    }  # fmt: skip
    sal_hash = config_dict_hash({"arch": "sal", "alignment": "manual", "ratio": "50-50",
                                 "preset": "mini"})  # fmt: skip
    assert t4[REACH, SAL] == {
        "table": "table4", "task": REACH, "procedure": SAL, "config_hash": sal_hash,
        "arch": "sal", "alignment": "manual", "ratio": "50-50", "seeds": 3, "seeds_reached": 2,
        "value": 0.75, "env_steps_k": pytest.approx(0.15),  # env steps 100 and 200
        "shared_settings": "",
    }  # fmt: skip
    hashes = {(r["table"], r["procedure"]): r["config_hash"] for r in rows}
    assert hashes["table1", SAL] == hashes["success", SAL] == sal_hash
    assert len({hashes["table4", p] for p in (SD, SAL, HFK)}) == 3
    t5 = _index(rows, "table5")
    assert t5[MICRO, SD]["value"] == 2.0 and t5[MICRO, SD]["seeds_reached"] == 2
    assert t5[MICRO, SAL]["value"] == 4 / 3 and t5[MICRO, SAL]["seeds_reached"] == 3
    assert t5[MICRO, HFK]["value"] == 1.0
    assert [r["task"] for r in rows if r["table"] == "table5" and r["procedure"] == SD] == [MICRO, "total"]
    t1 = _index(rows, "table1")
    # One name per procedure: Table 1's columns are named as in every other table.
    assert {p for _, p in t1} == {SD, SAL, HFK} == {p for _, p in t4}
    assert t1["total", SD]["value"] == 3.5
    assert t1["total", SAL]["value"] == pytest.approx(0.75 + 4 / 3)
    assert t1["total", "High FK"]["value"] == 5.0
    # Final success (last epoch), with the IQM over the 3 x 3 (run, task) scores of SAL.
    s = _index(rows, "success")
    assert (s[REACH, SAL]["value"], s[REACH, SAL]["min"], s[REACH, SAL]["max"]) == pytest.approx((0.6, 0.0, 0.9))
    assert s[REACH, SAL]["seeds_reached"] == 2 and s[PUSH, SD]["value"] == pytest.approx(0.2)
    # sorted: 0, .2, .2, .2, .9, .9, .9, .9, 1; drop 2 at each end: mean(.2, .2, .9, .9, .9)
    agg = s["iqm:all", SAL]
    assert agg["value"] == pytest.approx(0.62) and agg["ci_low"] <= 0.62 <= agg["ci_high"]
    assert agg["tasks"] == 3 and agg["seeds"] == 3
    assert ("iqm:all", SD) in s and s["iqm:fk", SD]["value"] == pytest.approx(0.9)


def md_table(md: str) -> dict[str, list[str]]:
    """A markdown table printed in parts (`salctl.reports.tables._column_groups`) put back
    together: row label -> its cells, the parts' columns in order (``"task"``: the headers)."""
    out: dict[str, list[str]] = {}
    for line in md.splitlines():
        if line.startswith("| ") and line.endswith(" |"):
            label, *cells = line[2:-2].split(" | ")
            out.setdefault(label, []).extend(cells)
    return out


def test_markdown_marks_what_beats_the_baseline(cli, db):
    res = cli("report", "tables", "--db", db)
    assert res.code == 0, res.err
    md = res.out
    t1 = md_table(md[md.index("### table1"):md.index("### table4")])
    assert t1["task"] == [SD, SAL, HFK]
    # Samples (M) / env steps (k) of the task to 90%, over the seeds that reached it.
    assert t1[REACH] == ["1.5 / 0.15k (2/2)", "**0.75** / 0.15k (2/3)", "3.0 / 0.3k (1/1)"]
    assert t1[PUSH] == ["- (0/2)", "- (0/3)", "1.0 / 0.1k (1/1)"]  # never reached: "-"
    assert t1[MICRO] == ["2.0 / 0.2k (2/2)", "**1.3** / 0.267k (3/3)", "**1.0** / 0.1k (1/1)"]
    assert t1["total (the paper's sum)"] == ["3.5", "2.1", "5.0"]
    assert t1["tasks reached"] == ["2/3", "2/3", "3/3"]
    assert t1["mean, 2 task(s) all reached"] == ["1.8 / 0.175k", "1.0 / 0.208k", "2.0 / 0.2k"]
    t4_md = md[md.index("### table4"):md.index("### table5")]
    t4 = md_table(t4_md)
    assert t4["task"] == [SD, SAL, HFK] and "**" not in t4_md
    assert t4["total (the paper's sum)"] == ["1.5", "0.75", "4.0"]
    assert "| IQM all |" in md and "0.62 [" in md


def test_the_help_and_the_docstring_say_what_a_never_reached_task_shows(cli, db):
    import salctl.reports.tables as tables

    md = cli("report", "tables", "--db", db).out
    assert f"| {PUSH} | - (0/2) |" in md  # no seed of single reached push
    text = re.sub(r"[\s│]+", " ", cli("report", "tables", "--help").out)
    assert "0 where none did" not in text
    assert "- (0/N) where none did, - where the procedure did not train the task" in text
    assert "tasks each column reached" in text and "every column reached" in text
    doc = " ".join(tables.__doc__.split())
    assert "0 when none did" not in doc and "the cell reads ``- (0/N)``" in doc


def test_csv_parses_back(cli, db, tmp_path):
    out = tmp_path / "csv"
    res = cli("report", "tables", "--db", db, "--format", "csv", "--out", str(out))
    assert res.code == 0, res.err
    assert res.out.split() == [str(out / f"{n}.csv") for n in ("table1", "table4", "table5", "success")]
    rows = list(csv.DictReader(io.StringIO((out / "table4.csv").read_text())))
    common = "mean, 1 task(s) all reached"
    assert [r["task"] for r in rows] == [REACH, PUSH, "total", "tasks reached", common]
    assert float(rows[0][SAL]) == 0.75 and rows[0][f"{SAL} seeds"] == "2/3"
    assert float(rows[1][SD]) == 0.0 and rows[1][f"{SD} seeds"] == "0/2"
    # Both measures: the env steps (thousands) beside the samples; none where none reached.
    assert float(rows[0][f"{SAL} env steps (k)"]) > 0 and rows[1][f"{SD} env steps (k)"] == ""
    assert float(rows[4][f"{SAL} env steps (k)"]) == float(rows[0][f"{SAL} env steps (k)"])
    assert float(rows[2][HFK]) == 4.0
    # The honest totals beside the paper's sum, as in the markdown: tasks reached, and the
    # mean over the tasks every column reached (reach: 1.5, 0.75, 3.0).
    assert [(rows[3][h], rows[3][f"{h} seeds"]) for h in (SD, SAL, HFK)] == [
        ("1", "1/2"), ("1", "1/2"), ("2", "2/2")]
    assert [float(rows[4][h]) for h in (SD, SAL, HFK)] == [1.5, 0.75, 3.0]
    t5 = list(csv.DictReader(io.StringIO((out / "table5.csv").read_text())))
    assert float(t5[0][SAL]) == 4 / 3
    printed = cli("report", "tables", "--db", db, "--format", "csv").out
    assert printed.startswith("# table1\n") and "# success\n" in printed


def test_latex_bold_and_escaping(cli, db, tmp_path):
    res = cli("report", "tables", "--db", db, "--format", "latex", "--out", str(tmp_path))
    assert res.code == 0, res.err
    tex = (tmp_path / "table1.tex").read_text()
    assert r"\textbf{0.75} / 0.15k (2/3)" in tex and r"\textbf{1.3} / 0.267k (3/3)" in tex
    assert r"\begin{tabular}{lrrr}" in tex and r"\toprule" in tex
    assert "\x00" not in tex and "\x01" not in tex
    t4 = (tmp_path / "table4.tex").read_text()
    assert r"FK\&MW(50/50)" in t4 and r"\textbf" not in t4 and r"mw/reach-v3" in t4
    assert r"\label{tab:table4}" in t4 and r"\%" in t4


def test_threshold_and_filters(cli, db):
    # At 0.5, single seed 0 reaches reach at epoch 1 (5/10): mean (1 + 1) / 2.
    t4 = _index(_long(cli, db, "--threshold", "0.5"), "table4")
    assert t4[REACH, SD]["value"] == 1.0
    rows = _long(cli, db, "--arch", "sal", "--ratio", "high-fk")
    assert {r["procedure"] for r in rows} == {HFK}
    rows = _long(cli, db, "--arch", "single")
    assert {r["table"] for r in rows} == {"table1", "table4", "table5", "success"}
    with ResultsDB(db) as store:
        ids = [r["run_id"] for r in store.list_runs(arch="sal", ratio="50-50")][:2]
    rows = _long(cli, db, "--runs", ",".join(ids))
    assert _index(rows, "table4")[REACH, SAL]["seeds"] == 2


def test_two_sal_alignments_get_named(cli, tmp_path):
    path = str(tmp_path / "two.db")
    with ResultsDB(path) as store:
        _add_run(store, "sal", "manual", "50-50", 0, 1.0, {REACH: [9, 9, 9]})
        _add_run(store, "sal", "unique", "50-50", 0, 1.0, {REACH: [0, 9, 9]})
        _add_run(store, "pad-max", "unique", "50-50", 0, 1.0, {REACH: [0, 0, 9]})
    rows = _long(cli, path)
    t4 = _index(rows, "table4")
    assert t4[REACH, "FK&MW(50/50) (MTA)"]["value"] == 1.0
    assert t4[REACH, "FK&MW(50/50) (unique)"]["value"] == 2.0
    assert t4[REACH, "pad-max / unique / 50-50"]["value"] == 3.0
    # Table 1 has the manual alignment's column, named as in Table 4.
    assert {p for _, p in _index(rows, "table1")} == {"FK&MW(50/50) (MTA)"}


# -- procedures: a column is a configuration ----------------------------------------------


MINI = PRESETS["mini"]


def _ramp(value: float) -> RunConfig:
    return replace(MINI, train=replace(MINI.train, ratio_ramp=value))


def _hash_of(config: RunConfig, arch: str, alignment: str, ratio: str) -> str:
    """The column hash of ``_add_run(..., config=config)`` runs: seed and tasks left out."""
    shared = replace(config, arch=arch, alignment=alignment, ratio=ratio).to_dict()
    return config_dict_hash({k: v for k, v in shared.items() if k not in ("seed", "tasks")})


def test_a_procedure_is_a_configuration(cli, tmp_path):
    assert MINI.train.ratio_ramp not in (0.5, 0.25)  # both differ from the preset
    path = str(tmp_path / "ramp.db")
    with ResultsDB(path) as store:
        # Two seeds of one configuration, and a run that differs from them only in the ramp.
        _add_run(store, "sal", "manual", "high-fk", 0, 1.0, {REACH: [9, 9, 9]}, config=_ramp(0.5))
        _add_run(store, "sal", "manual", "high-fk", 1, 1.0, {REACH: [0, 9, 9]}, config=_ramp(0.5))
        _add_run(store, "sal", "manual", "high-fk", 0, 1.0, {REACH: [0, 0, 9]}, config=_ramp(0.25))
    half, quarter = "High FK, train.ratio_ramp=0.5", "High FK, train.ratio_ramp=0.25"
    rows = _long(cli, path)
    t4 = _index(rows, "table4")
    assert {p for _, p in t4} == {half, quarter}
    assert (t4[REACH, half]["value"], t4[REACH, half]["seeds"]) == (1.5, 2)  # (1 + 2) / 2
    assert (t4[REACH, quarter]["value"], t4[REACH, quarter]["seeds"]) == (3.0, 1)
    hashes = {p: {r["config_hash"] for r in rows if r["procedure"] == p} for p in (half, quarter)}
    assert hashes == {half: {_hash_of(_ramp(0.5), "sal", "manual", "high-fk")},
                      quarter: {_hash_of(_ramp(0.25), "sal", "manual", "high-fk")}}  # fmt: skip
    assert hashes[half] != hashes[quarter]
    md = cli("report", "tables", "--db", path).out
    assert f"| task | {half} | {quarter} |" in md


def test_labels_name_what_differs_from_the_preset(cli, tmp_path):
    batch, episodes = MINI.sac.batch_size + 8, MINI.train.eval_episodes + 2
    two = replace(MINI, sac=replace(MINI.sac, batch_size=batch),
                  train=replace(MINI.train, eval_episodes=episodes))  # fmt: skip
    future = MINI.to_dict()
    future["train"]["future_knob"] = 2  # a field the config dataclasses do not have (yet)
    path = str(tmp_path / "labels.db")
    with ResultsDB(path) as store:
        for config in (MINI, two):
            _add_run(store, "sal", "manual", "50-50", 0, 1.0, {REACH: [9, 9, 9]}, config=config)
        for config in (MINI, PRESETS["cpu"]):
            _add_run(store, "sal", "manual", "high-fk", 0, 1.0, {REACH: [9, 9, 9]}, config=config)
        for config in (MINI, future):
            _add_run(store, "sal", "manual", "high-mw", 0, 1.0, {REACH: [9, 9, 9]}, config=config)
        # One configuration on overlapping task sets: two columns.
        _add_run(store, "pad-max", "unique", "50-50", 0, 1.0, {REACH: [9, 9, 9], PUSH: [9, 9, 9]},
                 config=MINI)  # fmt: skip
        _add_run(store, "pad-max", "unique", "50-50", 0, 1.0, {REACH: [0, 9, 9]}, config=MINI)
    rows = _long(cli, path)
    t4 = _index(rows, "table4")
    pad = "pad-max / unique / 50-50"
    assert [p for (t, p) in t4 if t == REACH] == [
        SAL,  # the preset's own configuration: the paper's name alone
        f"{SAL}, sac.batch_size={batch}, train.eval_episodes={episodes}",  # sorted
        f"{HFK}, preset=mini",  # each matches its preset: told apart by the preset
        f"{HFK}, preset=cpu",
        "High MW",
        "High MW, train.future_knob=2",
        f"{pad}, tasks=reach-v3+push-v3",
        f"{pad}, tasks=reach-v3",
    ]
    assert t4[REACH, f"{pad}, tasks=reach-v3"]["value"] == 2.0
    by_label = {r["procedure"]: r["config_hash"] for r in rows if r["table"] == "table4"}
    assert by_label[f"{pad}, tasks=reach-v3+push-v3"] == by_label[f"{pad}, tasks=reach-v3"]
    assert len(set(by_label.values())) == len(by_label) - 1  # only the task sets share one
    for table in ("table1", "success"):
        labels = [r["procedure"] for r in rows if r["table"] == table and r["task"] == REACH]
        assert len(labels) == len(set(labels)) > 1


def test_the_settings_every_column_shares_are_said_once_above_each_table(cli, tmp_path):
    cfg = replace(MINI, sac=replace(MINI.sac, batch_size=MINI.sac.batch_size + 8),
                  train=replace(MINI.train, eval_episodes=MINI.train.eval_episodes + 2))
    shared = f"sac.batch_size={cfg.sac.batch_size}, train.eval_episodes={cfg.train.eval_episodes}"
    path = str(tmp_path / "shared.db")
    with ResultsDB(path) as store:
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {REACH: [9, 9, 9]}, config=cfg)
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {MICRO: [0, 9, 9]}, config=cfg)
        _add_run(store, "sal", "manual", "50-50", 0, 0.5, {REACH: [0, 9, 9], MICRO: [9, 9, 9]},
                 config=cfg)  # fmt: skip
        for ramp in (0.5, 0.25):
            _add_run(store, "sal", "manual", "high-fk", 0, 1.0, {REACH: [0, 0, 9], MICRO: [9, 9, 9]},
                     config=replace(cfg, train=replace(cfg.train, ratio_ramp=ramp)))  # fmt: skip
    half, quarter = f"{HFK}, train.ratio_ramp=0.5", f"{HFK}, train.ratio_ramp=0.25"
    md = cli("report", "tables", "--db", path).out
    lines = md.splitlines()
    # Said once above each of the four tables, and in no header or cell.
    assert md.count(f"All procedures: {shared}.") == 4
    for name, end in (("table1", "### table4"), ("table4", "### table5"),
                      ("table5", "### success"), ("success", None)):
        part = md[md.index(f"### {name}"):md.index(end) if end else None]
        assert md_table(part)["task"] == [SD, SAL, half, quarter], name
    assert not any("batch_size" in ln for ln in lines if ln[:1] == "|")
    assert "### table1" in lines and max(map(len, lines)) <= 80
    # JSON keeps each column's whole label and says the shared part beside it.
    rows = _long(cli, path)
    assert {r["shared_settings"] for r in rows} == {shared}
    assert {r["procedure"] for r in rows} == {f"{SD}, {shared}", f"{SAL}, {shared}",
                                              f"{HFK}, {shared}, train.ratio_ramp=0.5",
                                              f"{HFK}, {shared}, train.ratio_ramp=0.25"}
    # CSV: a comment line above the header; LaTeX: the caption.
    out = tmp_path / "out"
    assert cli("report", "tables", "--db", path, "--format", "csv", "--out", str(out)).code == 0
    first, body = (out / "table4.csv").read_text().split("\n", 1)
    assert first == f"# All procedures: {shared}"
    t4 = list(csv.DictReader(io.StringIO(body)))
    assert list(t4[0]) == ["task", *[x for h in (SD, SAL, half, quarter)
                                     for x in (h, f"{h} env steps (k)", f"{h} seeds")]]
    assert (t4[0]["task"], float(t4[0][SAL])) == (REACH, 1.0)
    assert cli("report", "tables", "--db", path, "--format", "latex", "--out", str(out)).code == 0
    tex = (out / "table1.tex").read_text()
    caption = next(ln for ln in tex.splitlines() if ln.startswith(r"\caption{"))
    assert caption.endswith(r"All procedures: sac.batch\_size=" f"{cfg.sac.batch_size}, "
                            r"train.eval\_episodes=" f"{cfg.train.eval_episodes}.}}")
    assert r"Task & Single domain & FK\&MW(50/50) & High FK, train.ratio\_ramp=0.5 & " in tex
    assert tex.count("batch") == 1


def test_a_caption_wraps_at_80_columns_and_no_line_starts_a_markdown_block():
    from salctl.reports.tables import _prose

    text = f"{'a' * 40} {'b' * 37} - where none did; success >= 90%"
    assert _prose(text, 79).splitlines() == [f"{'a' * 40}",
                                             f"{'b' * 37} - where none did; success >= 90%"]
    for width in range(10, 90):
        lines = _prose(text + " of every " * 5 + "> 1. # + * |", width).splitlines()
        assert not any(re.match(r"([-+*>#|]|\d+[.)]) ", ln) for ln in lines)


def test_single_domain_runs_share_a_column(cli, tmp_path):
    path = str(tmp_path / "single.db")
    longer = replace(MINI, train=replace(MINI.train, epochs=5))
    with ResultsDB(path) as store:
        for seed in (0, 1):
            _add_run(store, "single", "manual", "50-50", seed, 1.0,
                     {REACH: [9, 9, 9], PUSH: [0, 9, 9]}, config=MINI)  # fmt: skip
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {MICRO: [0, 0, 9]}, config=MINI)
        # Disjoint tasks but another configuration: not merged.
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {MICRO: [9, 9, 9]}, config=longer)
    rows = _long(cli, path)
    t4, t5, t1 = (_index(rows, t) for t in ("table4", "table5", "table1"))
    assert {p for _, p in t4} == {SD}
    assert (t4[REACH, SD]["seeds"], t4[PUSH, SD]["value"]) == (2, 2.0)
    assert {p for _, p in t5} == {SD, f"{SD}, train.epochs=5"}
    assert (t5[MICRO, SD]["value"], t5[MICRO, SD]["seeds"]) == (3.0, 1)
    assert t5[MICRO, f"{SD}, train.epochs=5"]["value"] == 1.0
    assert t1["total", SD]["value"] == 1.0 + 2.0 + 3.0
    assert t1["total", SD]["tasks"] == 3
    shared = {t4[REACH, SD]["config_hash"], t5[MICRO, SD]["config_hash"]}
    assert shared == {_hash_of(MINI, "single", "manual", "50-50")}


@pytest.mark.parametrize(
    "args, message",
    [
        (["--arch", "pad-heads"], "no runs in {db} match --arch pad-heads"),
        (["--runs", "nope"], "no run 'nope' in {db}"),
        (["--format", "xls"], "unknown format 'xls'"),
        (["--threshold", "0"], "--threshold must be in (0, 1]"),
    ],
)
def test_table_errors(cli, db, args, message):
    res = cli("report", "tables", "--db", db, *args)
    assert res.code == 2 and res.out == ""
    assert message.format(db=db) in res.err and len(res.err.strip().splitlines()) == 1


def test_empty_or_missing_database(cli, tmp_path):
    missing = tmp_path / "missing.db"
    # The words of every command that reads a database (`salctl runs list` among them).
    said = cli("runs", "list", "--db", str(missing))
    assert said.code == 2 and said.err == f"salctl: error: no results database at {missing}\n"
    for args in (["tables", "--out", str(tmp_path / "o")], ["curves", "--out", str(tmp_path / "o")],
                 ["compare"]):
        res = cli("report", *args, "--db", str(missing))
        assert (res.code, res.out, res.err) == (2, "", said.err)
    assert list(tmp_path.iterdir()) == []  # reporting creates neither a database nor --out
    empty = tmp_path / "empty.db"
    ResultsDB(str(empty)).close()
    res = cli("report", "tables", "--db", str(empty))
    assert res.code == 2 and "no runs in" in res.err
    with ResultsDB(str(empty)) as store:
        _add_run(store, "sal", "manual", "50-50", 0, 1.0, {REACH: [9]}, epochs=0)
    res = cli("report", "curves", "--db", str(empty))
    assert res.code == 2 and "have no finished epoch yet" in res.err


# -- statistics ------------------------------------------------------------------------------


def test_iqm_hand_checked():
    assert iqm(np.arange(8.0)) == 3.5  # drop 0, 1 and 6, 7
    assert iqm(np.array([[0.0, 1, 2, 3], [4, 5, 6, 100]]).ravel()) == 3.5
    assert iqm(np.array([1.0, 2, 3])) == 2.0  # int(0.75) = 0: plain mean
    assert stratified_bootstrap(np.array([[0.0, 4], [1, 5], [2, 6], [3, 7]])).point == 3.5


def test_stratified_bootstrap_hand_checked():
    # Runs identical within each task: every resample is the data itself.
    same = np.array([[0.2, 0.5, 0.9]] * 4)
    ci = stratified_bootstrap(same)
    # 12 scores, 3 dropped at each end: mean(0.2, 0.5, 0.5, 0.5, 0.5, 0.9)
    assert (ci.point, ci.low, ci.high) == pytest.approx((3.1 / 6,) * 3)
    # One task, runs (0, 1): resample means 0, 0.5, 1 with probability 1/4, 1/2, 1/4.
    ci = stratified_bootstrap([[0.0, 1.0]], mean, reps=4000, seed=3)
    assert (ci.point, ci.low, ci.high) == (0.5, 0.0, 1.0)
    # Stratified: a task's runs are never mixed with another's, so with tasks (0, 0) and
    # (1, 1) the mean of every resample is exactly 0.5.
    ci = stratified_bootstrap([[0.0, 0.0], [1.0, 1.0]], mean)
    assert (ci.low, ci.high) == (0.5, 0.5)


def test_stratified_bootstrap_properties():
    rng = np.random.default_rng(0)
    few = rng.uniform(size=(3, 5))
    many = rng.uniform(size=(30, 5))
    a, b = stratified_bootstrap(few, seed=7), stratified_bootstrap(few, seed=7)
    assert a == b  # reproducible with the seed
    assert stratified_bootstrap(few, seed=8) != a
    for scores in (few, many):
        ci = stratified_bootstrap(scores)
        assert ci.low <= ci.point <= ci.high
    assert (lambda c: c.high - c.low)(stratified_bootstrap(many)) < a.high - a.low
    ragged = stratified_bootstrap([[0.1, 0.3], [0.5], [0.7, 0.8, 0.9]])
    assert ragged.point == pytest.approx(np.mean([0.3, 0.5, 0.7, 0.8]))


def test_matches_rliable():
    rliable = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    scores = np.random.default_rng(1).uniform(size=(6, 4))
    np.random.seed(0)  # rliable draws from numpy's global generator
    point, interval = rliable.get_interval_estimates(
        {"x": scores}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=5000
    )
    ours = stratified_bootstrap(scores, reps=5000)
    assert ours.point == pytest.approx(point["x"][0], abs=1e-12)
    assert ours.low == pytest.approx(interval["x"][0][0], abs=0.02)
    assert ours.high == pytest.approx(interval["x"][1][0], abs=0.02)


# -- compare ---------------------------------------------------------------------------------


def test_compare_gives_each_procedure_against_single_with_an_interval(cli, tmp_path):
    db = str(tmp_path / "c.db")
    with ResultsDB(db) as store:
        for seed in range(3):  # SAL ahead of single on reach at every seed; equal on push
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {REACH: [0, 2, 4 + seed]})
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {MICRO: [seed, 1, 1]})
            _add_run(store, "sal", "manual", "50-50", seed, 1.0,
                     {REACH: [5, 8, 10 - seed], MICRO: [1, 1, seed]})
        _add_run(store, "sal", "manual", "high-fk", 0, 1.0, {REACH: [9, 9, 9]}, epochs=2)
    res = cli("report", "compare", "--db", db, "--json")
    assert res.code == 0, res.err
    rows = {(r["task"], r["procedure"], r["metric"]): r for r in json.loads(res.out)}
    reach = rows[REACH, SAL, "success AUC"]
    # Areas over 3 epochs: SAL (0.5 + 0.8 + 1.0 - 0.1 s) / 3, single (0 + 0.2 + 0.4 + 0.1 s) / 3,
    # at s = 0, 1, 2: means 2.2 / 3 and 0.7 / 3. Every SAL seed above every single seed, but 3
    # against 3 seeds cannot reach p <= 0.05: the verdict says so, the interval stands beside.
    assert reach["difference"] == pytest.approx((2.2 - 0.7) / 3)
    assert reach["p"] == pytest.approx(0.1) and reach["low"] > 0
    assert reach["verdict"].startswith("no verdict possible: 3 against 3 seeds")
    assert (reach["seeds"], reach["single_seeds"], reach["epochs"]) == ([0, 1, 2], [0, 1, 2], 3)
    micro = rows[MICRO, SAL, "success AUC"]  # the same areas, seed by seed reversed
    assert micro["difference"] == pytest.approx(0.0, abs=1e-12)
    assert micro["verdict"].startswith("no verdict possible") and micro["p"] == 1.0
    one = rows[REACH, HFK, "success AUC"]  # one seed, two epochs: the areas over those two
    assert one["epochs"] == 2 and one["verdict"] == "too few seeds for an interval"
    assert one["difference"] == pytest.approx(0.9 - 0.1)
    assert (MICRO, HFK, "success AUC") not in rows  # High FK never trained the microwave
    md = cli("report", "compare", "--db", db).out
    assert f"| `{REACH}` | success AUC | 3 | {SAL} 0.733 (3) | 0.233 (3) | 0.500 [" in md
    # With --threshold, the tables' measure too: SAL reaches 40% on reach at epoch 1, single at 3.
    rows = json.loads(cli("report", "compare", "--db", db, "--threshold", "0.4", "--json").out)
    samples = [r for r in rows if r["metric"] == "samples to 40% (M)"]
    # None reached 40% on the microwave. High FK's run is complete after its 2 epochs, so its
    # first evaluation at 40% counts beside single's in epoch 3 (the areas stop at its 2).
    assert [(r["task"], r["procedure"]) for r in samples] == [(REACH, SAL), (REACH, HFK)]
    assert (samples[0]["mean"], samples[0]["single_mean"]) == (1.0, 3.0)
    assert samples[0]["verdict"].startswith("no verdict possible")  # 3 against 3 again
    assert (samples[1]["mean"], samples[1]["epochs"]) == (1.0, 3)
    assert samples[1]["verdict"] == "too few seeds for an interval"
    res = cli("report", "compare", "--db", db, "--threshold", "1.5")
    assert res.code == 2 and "Invalid value for '--threshold'" in res.err
    assert "less than or equal to 1" in res.err and len(res.err.strip().splitlines()) == 1
    res = cli("report", "compare", "--db", db, "--arch", "sal")
    assert res.code == 2 and "no run of architecture 'single' among the selected runs" in res.err
    assert len(res.err.strip().splitlines()) == 1


@pytest.mark.slow
def test_return_curves_are_drawn_on_request(cli, db, tmp_path):
    out = tmp_path / "fig"
    res = cli("report", "curves", "--db", db, "--out", str(out), "--metric", "return", "--json")
    assert res.code == 0, res.err
    assert json.loads(res.out) == [str(out / f"returns_{d}.{s}") for d in ("mw", "fk", "all")
                                   for s in ("png", "pdf")]
    res = cli("report", "curves", "--db", db, "--metric", "reward")
    assert res.code == 2 and "unknown metric 'reward'; valid metrics: success, return" in res.err


# -- curves ----------------------------------------------------------------------------------


def _check_images(paths):
    import matplotlib.image

    for p in paths:
        assert p.exists() and p.stat().st_size > 0
        if p.suffix == ".png":
            img = matplotlib.image.imread(p)
            h, w = img.shape[:2]
            assert w == pytest.approx(3.3 * 300, abs=2) and h > 300
        else:
            assert p.read_bytes().startswith(b"%PDF")


@pytest.mark.slow
@pytest.mark.parametrize("band", ["range", "ci"])
def test_curves_images(cli, db, tmp_path, band):
    out = tmp_path / "fig"
    res = cli("report", "curves", "--db", db, "--out", str(out), "--band", band, "--json")
    assert res.code == 0, res.err
    paths = [out / f"curves_{d}.{s}" for d in ("mw", "fk", "all") for s in ("png", "pdf")]
    assert json.loads(res.out) == [str(p) for p in paths]
    _check_images(paths)


def test_a_legend_says_shared_settings_once_and_wraps_long_labels():
    from salctl.reports.curves import LEGEND_WIDTH, legend_labels

    names, shared = legend_labels(["FE&FK&MW(33.3/33.3/33.3), train.epochs=10, sac.tau=0.01",
                                   "Single domain, train.epochs=10, sac.tau=0.01"])
    assert names == ["FE&FK&MW(33.3/33.3/33.3)", "Single domain"]
    assert shared == "train.epochs=10, sac.tau=0.01"
    names, shared = legend_labels(["Single domain, sac.batch_size=256", "High FK"])
    assert names == ["Single domain, sac.batch_size=256", "High FK"] and shared == ""
    (long,), shared = legend_labels(["pad-max / unique / 50-50, " + ", ".join(f"train.f{i}={i}" for i in range(9))])
    assert shared == "" and max(len(line) for line in long.splitlines()) <= LEGEND_WIDTH
    assert long.replace("\n", " ").startswith("pad-max / unique / 50-50, train.f0=0")


def test_curve_values(db):
    from salctl.reports.curves import curves
    from salctl.reports.tables import select

    sel = select(db, arch="sal", ratio="50-50")
    (c,) = curves(sel, [REACH], "range")
    assert list(c.epochs) == [1, 2, 3] and list(c.env_steps) == [100, 200, 300]
    assert c.mean == pytest.approx([0.3, 0.6, 0.6])
    assert list(c.low) == [0.0, 0.0, 0.0] and c.high == pytest.approx([0.9, 0.9, 0.9])
    res = select(db, arch="sal", ratio="50-50")
    (c,) = curves(res, [REACH, PUSH, MICRO], "ci")
    assert np.all(c.low <= c.mean + 1e-12) and np.all(c.mean <= c.high + 1e-12)


def test_curve_band_error(cli, db):
    res = cli("report", "curves", "--db", db, "--band", "sd")
    assert res.code == 2 and "unknown band 'sd'" in res.err


# -- end to end ------------------------------------------------------------------------------


@pytest.mark.slow
def test_mini_run_tables_and_curves(cli, tmp_path):
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", "mw/reach-v3,fk/microwave", "--db", db,
              "--device", "cpu", "--json")  # fmt: skip
    assert res.code == 0, res.err
    md = cli("report", "tables", "--db", db)
    assert md.code == 0, md.err
    assert "### table4" in md.out and "### table5" in md.out and "FK&MW(50/50)" in md.out
    rows = _long(cli, db)
    t4 = _index(rows, "table4")
    assert t4["mw/reach-v3", SAL]["seeds"] == 1
    assert _index(rows, "table5")["fk/microwave", SAL]["seeds"] == 1
    out = tmp_path / "fig"
    res = cli("report", "curves", "--db", db, "--out", str(out), "--json")
    assert res.code == 0, res.err
    from pathlib import Path

    _check_images([Path(p) for p in json.loads(res.out)])


def test_a_curve_point_needs_every_task_of_its_seed(tmp_path):
    from salctl.reports.curves import curves
    from salctl.reports.tables import select

    path = str(tmp_path / "ahead.db")
    with ResultsDB(path) as store:  # the Meta-World run of seed 0 is one epoch ahead
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {REACH: [0, 0, 10]}, config=MINI)
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {MICRO: [0, 0]}, epochs=2, config=MINI)
    (c,) = curves(select(path), [REACH, MICRO], "range")
    assert list(c.epochs) == [1, 2] and list(c.mean) == [0.0, 0.0]
    (c,) = curves(select(path), [REACH], "range", "mean_return")
    assert list(c.epochs) == [1, 2, 3]


@pytest.mark.slow
def test_the_task_grid_draws_each_task_alone_with_a_color_per_procedure(cli, tmp_path):
    import matplotlib.colors

    from salctl.reports.curves import task_grid
    from salctl.reports.tables import select

    db = str(tmp_path / "g.db")
    with ResultsDB(db) as store:
        for seed in range(2):
            # successes of 10 episodes per epoch
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {REACH: [1, 2, 3 + seed]})
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {MICRO: [0, 0, 0]})
            _add_run(store, "sal", "manual", "high-fk", seed, 1.0, {REACH: [5, 6, 7]})  # no kitchen
    fig = task_grid(select(db))
    grid = {(ax.get_subplotspec().rowspan.start, ax.get_title() or None): ax for ax in fig.axes}
    columns = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert sorted(columns) == sorted([REACH, MICRO]) and len(fig.axes) == 4  # success, return
    reach = next(ax for (row, title), ax in grid.items() if title == REACH)
    micro = next(ax for (row, title), ax in grid.items() if title == MICRO)
    assert [ln.get_label() for ln in reach.lines] == ["Single domain, n = 2 seeds", "High FK, n = 2 seeds"]
    assert [ln.get_label() for ln in micro.lines] == ["Single domain, n = 2 seeds"]  # High FK never trained it
    # Single domain's line keeps its color from column to column; each line is its own task's
    # mean over seeds, not a mean over the figure's tasks.
    assert matplotlib.colors.same_color(reach.lines[0].get_color(), micro.lines[0].get_color())
    assert list(reach.lines[0].get_ydata()) == pytest.approx([0.1, 0.2, 0.35])
    assert list(micro.lines[0].get_ydata()) == [0.0, 0.0, 0.0]
    returns = [ax for ax in fig.axes if ax.get_subplotspec().rowspan.start == 1]
    assert {ax.get_ylabel() for ax in returns} == {"mean return", ""}
    out = tmp_path / "fig"
    res = cli("report", "curves", "--db", db, "--out", str(out), "--per-task", "--json")
    assert res.code == 0, res.err
    assert json.loads(res.out)[-2:] == [str(out / "tasks.png"), str(out / "tasks.pdf")]
    assert (out / "tasks.pdf").read_bytes().startswith(b"%PDF")


def test_compare_says_the_settings_every_procedure_shares_once(cli, tmp_path):
    cfg = _ramp(0.5)  # every run: a ramp other than the preset's
    path = str(tmp_path / "shared.db")
    with ResultsDB(path) as store:
        for seed in range(2):
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {REACH: [0, 1, 2 + seed]}, config=cfg)
            _add_run(store, "sal", "manual", "high-fk", seed, 1.0, {REACH: [5, 6, 7]}, config=cfg)
    res = cli("report", "compare", "--db", path)
    assert res.code == 0, res.err
    assert res.out.startswith("All procedures: train.ratio_ramp=0.5.\n\n| task |")
    assert f"| `{REACH}` | success AUC | 3 | High FK 0.600 (2) |" in res.out
    assert res.out.count("ratio_ramp") == 1
    rows = json.loads(cli("report", "compare", "--db", path, "--json").out)  # JSON keeps whole labels
    assert {r["procedure"] for r in rows} == {"High FK, train.ratio_ramp=0.5"}


def test_the_task_grid_legend_fits_a_narrow_figure(tmp_path):
    from salctl.reports.curves import task_grid
    from salctl.reports.tables import select

    db = str(tmp_path / "n.db")
    with ResultsDB(db) as store:  # four procedures with long labels, on two tasks
        for arch in ("sal", "pad-heads", "pad-max", "trans-max"):
            _add_run(store, arch, "unique", "50-50", 0, 1.0, {REACH: [1, 2, 3], MICRO: [0, 0, 1]})
    fig = task_grid(select(db))
    fig.canvas.draw()
    (legend,) = fig.legends
    box, page = legend.get_window_extent(), fig.bbox
    assert len(legend.get_texts()) == 4
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0  # nothing cut off
    lowest = min(ax.get_tightbbox().y0 for ax in fig.axes)
    assert box.y1 <= lowest + 1  # below the panels, not over them


# -- what a reader of the figures can trust ---------------------------------------------------


def _figures(sel, band="range"):
    """Every figure `report curves --per-task` draws, success and return: (name, Figure)."""
    from salctl.reports.curves import curve_figures, task_grid

    return [*curve_figures(sel, band), *curve_figures(sel, band, "mean_return"),
            ("tasks", task_grid(sel, band))]


def _close(figs):
    import matplotlib.pyplot as plt

    for _, fig in figs:
        plt.close(fig)


@pytest.mark.parametrize("band", ["range", "ci"])
def test_legends_and_captions_stand_outside_the_data(tmp_path, band):
    from salctl.reports.tables import select

    path = str(tmp_path / "out.db")
    with ResultsDB(path) as store:  # every run with a setting other than the preset's
        for seed in range(2):
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {REACH: [1, 5, 9], PUSH: [0, 0, 0]},
                     config=_ramp(0.5))
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {MICRO: [9, 9, 9]}, config=_ramp(0.5))
            _add_run(store, "sal", "manual", "50-50", seed, 1.0,
                     {REACH: [9, 9, 9], PUSH: [0, 0, 0], MICRO: [0, 0, 0]}, config=_ramp(0.5))
    figs = _figures(select(path), band)
    assert [n for n, _ in figs] == ["curves_mw", "curves_fk", "curves_all", "returns_mw", "returns_fk",
                                    "returns_all", "tasks"]
    for name, fig in figs:
        fig.canvas.draw()
        assert all(ax.get_legend() is None for ax in fig.axes), name  # no legend in an axes
        (legend,) = fig.legends
        (caption,) = [t for t in fig.texts if "shaded:" in t.get_text()]
        words = caption.get_text().replace("\n", " ")
        assert "All: train.ratio_ramp=0.5." in words, name  # the settings note is the caption's
        assert ("min-max over seeds" if band == "range" else "95% stratified-bootstrap CI") in words
        page = fig.bbox
        for box in (legend.get_window_extent(), caption.get_window_extent()):
            assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1
            for ax in fig.axes:
                assert not box.overlaps(ax.get_window_extent()), (name, ax.get_title())
        assert not legend.get_window_extent().overlaps(caption.get_window_extent())
        if fig.get_suptitle():  # a title above the panels, whole on the page
            box = fig._suptitle.get_window_extent()
            assert page.x0 <= box.x0 and box.x1 <= page.x1 and box.y1 <= page.y1
        assert legend.get_frame_on()
        assert not any("ratio_ramp" in t.get_text() for ax in fig.axes for t in ax.texts)
    _close(figs)


def test_every_legend_entry_says_how_many_seeds_it_averages(tmp_path):
    from salctl.reports.tables import select

    path = str(tmp_path / "seeds.db")
    with ResultsDB(path) as store:
        # Single domain: two seeds on reach, the second one epoch behind; one on the microwave.
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {REACH: [1, 2, 3]})
        _add_run(store, "single", "manual", "50-50", 1, 1.0, {REACH: [1, 2]}, epochs=2)
        _add_run(store, "single", "manual", "50-50", 0, 1.0, {MICRO: [0, 0, 0]})
        for seed in range(3):  # SAL: three seeds on every task
            _add_run(store, "sal", "manual", "50-50", seed, 0.5, {REACH: [0, 5, 9], MICRO: [0, 0, 1]})
    figs = dict(_figures(select(path)))
    entries = {name: [t.get_text() for t in fig.legends[0].get_texts()] for name, fig in figs.items()}
    assert all("n = " in e for es in entries.values() for e in es)
    assert entries["curves_mw"] == ["Single domain, n = 1–2 seeds", "FK&MW(50/50), n = 3 seeds"]
    assert entries["curves_fk"] == ["Single domain, n = 1 seed", "FK&MW(50/50), n = 3 seeds"]
    assert entries["tasks"] == ["Single domain, n = 1–2 seeds", "FK&MW(50/50), n = 3 seeds"]

    def caption(name):
        (text,) = [t.get_text() for t in figs[name].texts if "shaded:" in t.get_text()]
        return text.replace("\n", " ")

    assert "Where n is a range, not every point averages as many seeds" in caption("curves_mw")
    assert "Where n is a range" not in caption("curves_fk")
    # The seed one epoch behind completed there (planned 3): it stopped early, and the captions
    # of the figures it is in say what that does to the lines.
    assert ("1 of 5 runs stopped before their last epoch, once every task had held the threshold"
            in caption("curves_mw"))
    assert "1 of 6 runs stopped before their last epoch" in caption("tasks")
    assert "stopped before their last epoch" not in caption("curves_fk")
    # The task grid says which task has how many.
    assert ("Seeds differ per task: Single domain: n = 1–2 seeds on mw/reach-v3, n = 1 seed on "
            "fk/microwave.") in caption("tasks")
    assert "FK&MW(50/50): n" not in caption("tasks")
    # Each panel's line says its own count: 2 seeds at the first two evaluations, 1 at the third.
    reach = next(ax for ax in figs["tasks"].axes if ax.get_title() == REACH)
    assert [ln.get_label() for ln in reach.lines] == ["Single domain, n = 1–2 seeds", "FK&MW(50/50), n = 3 seeds"]
    _close(figs.items())


def test_returns_are_drawn_per_domain_never_averaged_across_domains(tmp_path):
    from salctl.reports.curves import curve_figures, curves
    from salctl.reports.tables import select

    path = str(tmp_path / "ret.db")
    with ResultsDB(path) as store:  # Meta-World returns in the thousands, the kitchen's in tens
        for seed in range(2):
            _add_run(store, "sal", "manual", "50-50", seed, 0.5, {REACH: [0, 1, 2], MICRO: [0, 0, 0]},
                     returns={REACH: [1000.0, 2000.0 + seed, 3000.0], MICRO: [10.0, 20.0, 30.0 + seed]})
            _add_run(store, "single", "manual", "50-50", seed, 1.0, {MICRO: [0, 0, 0]},
                     returns={MICRO: [5.0, 6.0, 7.0]})
    sel = select(path)
    figs = dict(curve_figures(sel, metric="mean_return"))
    both = figs["returns_all"]
    assert [ax.get_title() for ax in both.axes] == ["Meta-World (1 task)", "Franka Kitchen (1 task)"]
    assert {ax.get_ylabel() for ax in both.axes} == {"mean return"}
    for ax, tasks in zip(both.axes, ([REACH], [MICRO]), strict=True):
        want = {c.label: list(c.mean) for c in curves(sel, tasks, metric="mean_return")}
        got = {ln.get_label().split(", n = ")[0]: list(ln.get_ydata()) for ln in ax.lines}
        assert got == want  # each line is one domain's mean, never a mean over both
    (mw, fk) = both.axes
    assert max(max(ln.get_ydata()) for ln in fk.lines) <= 31 < 1000 <= min(min(ln.get_ydata()) for ln in mw.lines)
    assert [ln.get_label() for ln in mw.lines] == ["FK&MW(50/50), n = 2 seeds"]  # single never trained mw
    # Success rates share one scale: their all-task figure stays one panel.
    success = dict(curve_figures(sel))
    assert len(success["curves_all"].axes) == 1
    _close([*figs.items(), *success.items()])


def test_coinciding_lines_all_stay_visible(tmp_path):
    from salctl.reports.tables import select

    path = str(tmp_path / "zero.db")
    with ResultsDB(path) as store:  # five procedures, every one at zero success everywhere
        for arch in ("single", "sal", "pad-heads", "pad-max", "trans-max"):
            for seed in range(2):
                if arch == "single":
                    _add_run(store, arch, "manual", "50-50", seed, 1.0, {REACH: [0, 0, 0]})
                    _add_run(store, arch, "manual", "50-50", seed, 1.0, {MICRO: [0, 0, 0]})
                else:
                    _add_run(store, arch, "unique", "50-50", seed, 1.0, {REACH: [0, 0, 0], MICRO: [0, 0, 0]})
    figs = _figures(select(path))
    styles: dict[str, tuple] = {}
    for name, fig in figs:
        for ax in fig.axes:
            lines = ax.lines
            assert len(lines) == 5, (name, ax.get_title())
            assert all(list(ln.get_ydata()) == [0.0, 0.0, 0.0] for ln in lines)  # nothing offset
            pairs = [(ln.get_linestyle(), ln.get_marker()) for ln in lines]
            assert len(set(pairs)) == len(pairs), (name, pairs)
            assert all(m not in (None, "None", "", " ") for _, m in pairs)
            assert all(ln.get_markerfacecolor() == "none" for ln in lines)  # hollow: marks under show
            widths = [ln.get_linewidth() for ln in lines]  # in drawing order: later ones thinner
            assert widths == sorted(widths, reverse=True) and widths[0] > widths[-1]
            for ln in lines:  # one procedure, one look, in every panel of every figure
                key = ln.get_label().split(", n = ")[0]
                look = (ln.get_linestyle(), ln.get_marker(), ln.get_color())
                assert styles.setdefault(key, look) == look
        handles = fig.legends[0].legend_handles
        assert len({(h.get_linestyle(), h.get_marker()) for h in handles}) == 5
    _close(figs)


def test_a_learning_study_draws_the_current_version_and_each_tasks_versions_apart(
        tmp_path, monkeypatch):
    """``tasks`` holds the procedures on the current reward versions only; ``versions-TASK``
    every version of a task trained on several, newest first."""
    import salctl.reports.curves as curves
    from salctl.envs.registry import current_reward_versions, first_reward_versions
    from salctl.reports import learning
    from salctl.reports.selection import select

    now, first = current_reward_versions(), first_reward_versions()
    assert now != first
    path = str(tmp_path / "k.db")
    with ResultsDB(path) as store:
        old = _add_run(store, "single", "unique", "50-50", 0, 1.0, {MICRO: [0, 0, 0]},
                       config={"reward_versions": first})
        new = [_add_run(store, "single", "unique", "50-50", seed, 1.0, {MICRO: [0, 5, 9]},
                        config={"reward_versions": now}) for seed in (0, 1)]
        slide = _add_run(store, "single", "unique", "50-50", 0, 1.0,
                         {"fk/slide-cabinet": [0, 9, 9]}, config={"reward_versions": now})
    drawn = {}

    def spy(sel, out, band="range", name="tasks"):
        drawn[name] = sel
        return [out / f"{name}.png"]

    monkeypatch.setattr(curves, "plot_task_grid", spy)
    paths = learning.figures(select(path), tmp_path)
    assert [p.name for p in paths] == ["tasks.png", "versions-microwave.png"]
    runs = lambda sel: {r.run_id for c in sel.columns for r in c.runs}  # noqa: E731
    assert runs(drawn["tasks"]) == {*new, slide}
    assert sorted(drawn["tasks"].tasks) == sorted([MICRO, "fk/slide-cabinet"])
    versions = drawn["versions-microwave"]
    assert runs(versions) == {old, *new} and versions.tasks == [MICRO]
    assert set(versions.frame["task"]) == {MICRO}
    assert [c.config["reward_versions"] for c in versions.columns] == [now, first]


def test_a_wide_table_is_printed_in_parts_that_fit_80_columns(cli):
    """The committed cpu study has four procedures of "2.0 / 16.7k (3/3)" cells: one table of
    them passes 100 characters, so it is printed as parts, each with every row."""
    from pathlib import Path

    db = Path(__file__).resolve().parents[1] / "docs/studies/table1-cpu/results.db"
    md = cli("report", "tables", "--db", str(db)).out
    assert max(map(len, md.splitlines())) <= 80
    t1 = md[md.index("### table1"):md.index("### table4")]
    headers = [ln for ln in t1.splitlines() if ln.startswith("| task |")]
    assert len(headers) == 2
    assert sum(h.count(" | ") for h in headers) == 4  # four procedures, each in one part
    for part in t1.split("| task |")[1:]:
        assert "| mw/drawer-close-v3 |" in part and "| tasks reached |" in part


def test_env_steps_past_a_million_print_in_thousands_not_in_scientific_notation():
    from salctl.reports.tables import thousands

    assert [thousands(v) for v in (20.0, 53.333, 999.0, 1050.0, 2000.0)] == [
        "20k", "53.3k", "999k", "1,050k", "2,000k"]


def test_a_report_above_90_percent_warns_of_the_runs_that_stopped_once_they_held_90():
    from salctl.reports.selection import Column, RunInfo, Selection

    def sel(*held):
        runs = [RunInfo(f"r{i}", i, "completed", ("mw/reach-v3",), h) for i, h in enumerate(held)]
        col = Column("Single domain", "single", "unique", "50-50", "cpu", runs)
        return Selection("x.db", [col], None, ["mw/reach-v3"])

    assert sel(True, False).held_warning(0.9) is None
    assert sel(False, False).held_warning(1.0) is None
    text = sel(True, False, True).held_warning(1.0)
    assert text.startswith("warning: 2 run(s) stopped once every task had held 90%") and "reach 100%" in text
