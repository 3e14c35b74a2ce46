"""The command line end to end: real environments, a real SQLite file."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from salctl.db import ResultsDB
from salctl.envs.registry import PAPER_DOMAINS


def test_help_is_instant_and_imports_nothing_heavy():
    code = (
        "import sys; from salctl.cli import app; "
        "heavy = [m for m in ('torch', 'mujoco', 'metaworld', 'sqlalchemy', 'pandas', 'gymnasium') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_envs_json_lists_twenty_tasks(cli):
    res = cli("envs", "--json")
    assert res.code == 0
    rows = [r for r in json.loads(res.out) if r["domain"] in PAPER_DOMAINS]
    assert len(rows) == 20
    assert set(rows[0]) == {"key", "domain", "task", "obs_dim", "action_dim", "max_episode_steps", "reward", "success", "proof"}
    by_key = {r["key"]: r for r in rows}
    assert by_key["mw/reach-v3"]["obs_dim"] == 39 and by_key["mw/reach-v3"]["action_dim"] == 4
    assert by_key["fk/kettle"]["obs_dim"] == 62 and by_key["fk/kettle"]["action_dim"] == 9
    assert "pick-place" in by_key["fk/kettle"]["reward"]
    assert "upright" in by_key["fk/kettle"]["success"]
    assert "scripted solver" in by_key["fk/kettle"]["proof"]
    assert "beyond the arm's reach" in by_key["fk/left-hinge-cabinet"]["proof"]


def test_envs_table(cli):
    res = cli("envs")
    assert res.code == 0 and "fk/top-left-burner" in res.out


def test_alignment_show_and_random(cli, tmp_path):
    res = cli("alignment", "show", "manual", "--json")
    assert res.code == 0
    assert json.loads(res.out)["ids"]["fk/kettle"] == json.loads(res.out)["ids"]["mw/pick-place-v3"]
    out = tmp_path / "r.yaml"
    assert cli("alignment", "random", "--seed", "11", "--out", str(out)).code == 0
    res = cli("alignment", "show", str(out), "--json")
    assert res.code == 0
    paired = [keys for keys in json.loads(res.out)["groups"].values()
              if keys[0].split("/")[0] in PAPER_DOMAINS]  # a plugin's tasks: IDs of their own
    assert len(paired) == 10 and all(len(keys) == 2 for keys in paired)


@pytest.mark.slow
def test_train_mini_writes_every_epoch(cli, tmp_path):
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", "mw/reach-v3,fk/microwave", "--ratio", "high-fk",
              "--db", db, "--device", "cpu", "--json")
    assert res.code == 0, res.err
    out = json.loads(res.out)  # stdout holds only the JSON object
    assert out["status"] == "completed" and set(out["final"]) == {"mw/reach-v3", "fk/microwave"}
    shown = cli("runs", "show", out["run_id"], "--db", db, "--json")
    run = json.loads(shown.out)
    assert (run["arch"], run["alignment"], run["ratio"], run["seed"]) == ("sal", "manual", "high-fk", 0)
    assert [e["epoch"] for e in run["epochs"]] == [1, 2]
    last = run["epochs"][-1]
    assert last["env_steps"] == 80 and last["gradient_steps"] > 0
    # High FK at the start: FK's task got more samples than MW's.
    tasks = last["tasks"]
    assert tasks["fk/microwave"]["samples_updated"] > tasks["mw/reach-v3"]["samples_updated"] > 0
    assert last["shares"]["fk"] > 0.5
    listed = json.loads(cli("runs", "list", "--db", db, "--json").out)
    assert [r["run_id"] for r in listed] == [out["run_id"]]
    assert listed[0]["epochs_done"] == 2
    with ResultsDB(db) as store:
        kinds = [(a["epoch"], a["kind"]) for a in store.artifacts(out["run_id"])]
    assert kinds == [(1, "latents"), (2, "latents")]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--tasks", "mw/reach"], "unknown task 'reach' in domain 'mw'"),
        (["--ratio", "70-30"], "unknown ratio '70-30'"),
        (["--alignment", "nowhere"], "unknown alignment 'nowhere'"),
        (["--arch", "transformer"], "unknown arch 'transformer'"),
        (["--config", "huge"], "unknown config 'huge'"),
        (["--tasks", "mw/reach-v3", "--ratio", "high-fk"], "needs a run with tasks of 'fk'"),
        (["--tasks", "mw/reach-v3,fk/kettle", "--arch", "single"], "arch 'single' trains one domain"),
        (["--tasks", "fk/microwave,fk/left-hinge-cabinet,fk/kettle", "--arch", "single",
          "--alignment", "manual"],
         "alignment manual gives fk/microwave, fk/left-hinge-cabinet one slot"),
    ],
)
def test_bad_input_fails_before_any_row(cli, tmp_path, args, message):
    db = str(tmp_path / "r.db")
    res = cli("train", "--db", db, *args)
    assert res.code == 2
    assert message in res.err and res.err.count("\n") == 1
    with ResultsDB(db) as store:
        assert store.list_runs() == []


def test_unknown_run_is_one_line(cli, tmp_path):
    db = str(tmp_path / "r.db")
    with ResultsDB(db):
        pass  # an empty results database: the run, not the file, is what is missing
    res = cli("runs", "show", "abc", "--db", db)
    assert res.code == 2 and "abc" in res.err and res.err.count("\n") == 1


@pytest.mark.slow
def test_crash_marks_the_run_failed_and_resume_completes_it(cli, tmp_path, monkeypatch):
    import math

    from salctl.sac import MultiTaskSAC

    db = str(tmp_path / "r.db")
    args = ("--config", "mini", "--tasks", "mw/reach-v3,fk/slide-cabinet", "--device", "cpu", "--db", db)
    ref = json.loads(cli("train", *args, "--json").out)

    real = MultiTaskSAC.update

    def poisoned(self, batches):
        stats = real(self, batches)
        if self.updates > 15:  # inside epoch 2 of mini
            stats["actor_loss"] = math.nan
        return stats

    monkeypatch.setattr(MultiTaskSAC, "update", poisoned)
    res = cli("train", *args, "--json")
    assert res.code == 2 and "training diverged at epoch 2" in res.err
    runs = json.loads(cli("runs", "list", "--db", db, "--json").out)
    failed = next(r for r in runs if r["run_id"] != ref["run_id"])
    assert failed["status"] == "failed" and "actor_loss is nan" in failed["error"]
    assert failed["epochs_done"] == 1  # the finished epoch is kept

    monkeypatch.setattr(MultiTaskSAC, "update", real)
    res = cli("train", "--resume", failed["run_id"], "--db", db, "--json")
    assert res.code == 0, res.err
    resumed = json.loads(res.out)
    assert resumed["status"] == "completed" and resumed["final"] == ref["final"]
    a = json.loads(cli("runs", "show", ref["run_id"], "--db", db, "--json").out)["epochs"]
    b = json.loads(cli("runs", "show", failed["run_id"], "--db", db, "--json").out)["epochs"]
    strip = lambda es: [{k: v for k, v in e.items() if k != "wall_time_s"} for e in es]  # noqa: E731
    assert strip(a) == strip(b)


@pytest.mark.parametrize(
    "train, message",
    [
        ("{vector: threads}", "unknown train.vector 'threads'; valid: sync, async"),
        ("{updates_per_step: 0}", "train.updates_per_step must be at least 1"),
        ("{warmup_steps: -5}", "train.warmup_steps, train.ratio_ramp and train.ratio_ramp_steps must not be negative"),
        ("{}\nsac: {actor_update: both}", "unknown sac.actor_update 'both'; valid: per-domain, joint"),
        ("{eval_goals: all}", "unknown train.eval_goals 'all'; valid: cycle, random"),
        ("{affinity_space: weights}",
         "unknown train.affinity_space 'weights'; valid: action, parameters"),
    ],
)
def test_bad_config_values_fail_before_any_row(cli, tmp_path, train, message):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"preset: mini\ntrain: {train}\n")
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", str(cfg), "--db", db)
    assert res.code == 2 and message in res.err
    with ResultsDB(db) as store:
        assert store.list_runs() == []


def test_help_texts_say_the_paper_batch_and_the_tensorboard_extra(cli):
    """Rich reads [tensorboard] as markup unless escaped; the paper preset's batch is 1280."""
    import re

    out = re.sub(r"[\s│]+", " ", cli("train", "--help").out)
    assert "pip install 'salctl[tensorboard]'" in out
    assert "paper preset 1280" in out and "paper preset 640" not in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--seed", "-1"], "Invalid value for '--seed'"),
        (["train", "--seed", str(2**32)], "less than or equal to 4294967295"),
        (["train", "--epochs", "0"], "Invalid value for '--epochs'"),
        (["train", "--video-every", "-1"], "Invalid value for '--video-every'"),
        (["train", "--stop-after-held", "-1"], "Invalid value for '--stop-after-held'"),
        (["train", "--no-such-option"], "No such option: --no-such-option"),
        (["study", "run", "table1", "--scale", "mini", "--seed", "-1"], "Invalid value for '--seed'"),
        (["study", "run", "table1", "--scale", "mini", "--seeds", "0"], "--seeds must be at least 1"),
        (["study", "run", "table1", "--scale", "mini", "--workers", "0"], "Invalid value for '--workers'"),
        (["alignment", "random", "--seed", "-1"], "Invalid value for '--seed'"),
        (["tsne", "--run", "abc", "--seed", "-1"], "Invalid value for '--seed'"),
        (["render", "--scripted", "mw/reach-v3", "--out", "x.gif", "--seed", "-1"], "Invalid value for '--seed'"),
        (["report", "tables", "--threshold", "1.5"], "Invalid value for '--threshold'"),
        (["runs", "list", "--limit", "0"], "Invalid value for '--limit'"),
    ],
)
def test_bad_numbers_are_one_line_exit_2_and_write_nothing(cli, tmp_path, args, message):
    db = tmp_path / "r.db"
    where = [] if args[0] == "alignment" else ["--db", str(db)]  # alignment random has no database
    res = cli(*args, *where, *(["--device", "cpu"] if args[0] == "train" else []))
    assert res.code == 2, res.err
    assert message in res.err and res.err.count("\n") == 1 and res.err.startswith("salctl: error: ")
    assert not db.exists()


@pytest.mark.parametrize("seed", ["-1", "4294967296", "1.5"])
def test_a_config_or_spec_seed_out_of_range_fails_before_any_row(cli, tmp_path, seed):
    db = str(tmp_path / "r.db")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"preset: mini\nseed: {seed}\n")
    res = cli("train", "--config", str(cfg), "--tasks", "mw/reach-v3", "--db", db, "--device", "cpu")
    assert res.code == 2 and "seed must be an integer from 0 to 4294967295" in res.err
    assert res.err.count("\n") == 1
    spec = tmp_path / "s.yaml"
    spec.write_text(f"config: mini\ntasks: mw/reach-v3\nseed: [0, {seed}]\n")
    res = cli("sweep", str(spec), "--db", db, "--device", "cpu")
    assert res.code == 2 and "seed" in res.err and res.err.count("\n") == 1
    with ResultsDB(db) as store:
        assert store.list_runs() == []


def test_envs_is_readable_at_80_columns_and_wide_keeps_every_field(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    res = cli("envs")
    assert res.code == 0, res.err
    lines = res.out.splitlines()
    assert len(lines) <= 60 and max(map(len, lines)) <= 80
    rows = [r for r in json.loads(cli("envs", "--json").out) if r["domain"] in PAPER_DOMAINS]
    for r in rows:  # each task on a line of its own, its key whole, its solver's verdict beside it
        line = next(ln for ln in lines if ln.startswith(r["key"] + " "))
        assert re.split(r"\s{2,}", line)[2] == ("no" if r["key"] == "fk/left-hinge-cabinet" else "yes")
    assert "mw: Meta-World, 39 obs, 4 actions" in res.out and "fk: Franka Kitchen, 62 obs, 9 actions" in res.out
    assert "microhandle_site" not in res.out  # the asides are --wide's
    monkeypatch.setenv("COLUMNS", "1000")  # nothing folded
    wide = cli("envs", "--wide").out
    assert all(r["success"] in wide and r["proof"] in wide for r in rows)


class _StoppedTrainer:
    """A `salctl.training.Trainer` that records one epoch, then is stopped by Ctrl-C."""

    epoch = recorded_epoch = env_steps = 0

    def __init__(self, plan, run_dir, settings=None, eval_by_place=False):
        self.tasks = list(plan.task_keys)

    def resume(self, notice):
        return None

    def run(self, on_epoch, on_artifact, on_progress, observers=()):
        from salctl.records import EpochRecord, TaskEpoch

        on_epoch(EpochRecord(epoch=1, env_steps=10, gradient_steps=1, wall_time_s=0.1,
                             shares={"mw": 1.0}, tasks=tuple(TaskEpoch(t, 0, 1, 0.0, 10, 10) for t in self.tasks)))
        raise KeyboardInterrupt


def test_ctrl_c_says_what_was_kept_and_how_to_resume(cli, tmp_path, monkeypatch):
    import types

    # The trainer's module stands in for salctl.training, whose torch takes seconds to import.
    monkeypatch.setitem(sys.modules, "salctl.training",
                        types.SimpleNamespace(Trainer=_StoppedTrainer))
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", "mw/reach-v3", "--arch", "single",
              "--db", db, "--device", "cpu")
    assert res.code == 130
    with ResultsDB(db) as store:
        (run,) = store.list_runs()
    run_id = run["run_id"]
    assert run["status"] == "failed" and run["error"] == "interrupted" and run["epochs_done"] == 1
    last = res.err.strip().splitlines()[-1]
    assert last == (f"salctl: interrupted: run {run_id} kept 1/2 epoch(s) in {db}; resume it with "
                    f"`salctl runs resume {run_id} --db {db}`")
    res = cli("runs", "resume", run_id[:6], "--db", db)  # stopped again: the same line
    assert res.code == 130 and res.err.strip().splitlines()[-1] == last


def test_the_progress_line_shows_the_epoch_being_trained_at_80_columns(capsys, monkeypatch):
    import types

    from salctl.cli._progress import TrainProgress

    monkeypatch.setenv("COLUMNS", "80")
    with TrainProgress("335774176cb6") as progress:  # a salctl.training.Progress, without torch
        progress.update(types.SimpleNamespace(epoch=12, epochs=200, step=50, steps=100,
                                              env_steps_per_s=1234.0, updates_per_s=56.7,
                                              mean_success=0.25, phase="train"))
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert len(line) <= 80
    assert re.search(r"335774176cb6 epoch +12/200 ", line) and "success 0.250" in line


def _leaf_commands():
    """Every command of `salctl` as its words, e.g. ("runs", "show")."""
    import typer

    from salctl.cli import app

    def walk(cmd, words):
        subs = getattr(cmd, "commands", None)
        if not subs:
            return [(words, cmd)]
        return [leaf for name, sub in subs.items() for leaf in walk(sub, (*words, name))]

    return walk(typer.main.get_command(app), ())


@pytest.mark.parametrize("words", [w for w, _ in _leaf_commands()], ids=" ".join)
def test_every_command_takes_json_as_the_readme_says(words):
    cmd = dict(_leaf_commands())[words]
    assert any("--json" in p.opts for p in cmd.params), f"salctl {' '.join(words)} has no --json"


def test_json_of_alignment_random_report_tables_and_worker(cli, tmp_path):
    res = cli("alignment", "random", "--seed", "3", "--json")
    got = json.loads(res.out)
    assert got["name"] == "random-3" and len(got["ids"]) == 20 and got["out"] is None
    out = tmp_path / "a.yaml"
    got = json.loads(cli("alignment", "random", "--seed", "3", "--out", str(out), "--json").out)
    assert got["out"] == str(out) and out.exists()

    from tests.test_reports import _add_run

    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        run_id = _add_run(store, "single", "unique", "50-50", 0, 1.0, {"mw/reach-v3": [5, 9, 10]})
    rows = json.loads(cli("report", "tables", "--db", db, "--json").out)
    assert rows == json.loads(cli("report", "tables", "--db", db, "--format", "json").out)
    paths = json.loads(cli("report", "tables", "--db", db, "--json", "--out", str(tmp_path / "t")).out)
    assert paths and all(p.endswith(".json") for p in paths)
    res = cli("report", "tables", "--db", db, "--json", "--format", "csv")
    assert res.code == 2 and res.err.count("\n") == 1
    res = cli("worker", run_id, "--db", db, "--json")  # completed: nothing to do, said on stderr
    assert res.code != 0 and res.out == "" and "already completed" in res.err


def test_the_default_out_of_the_reports_is_untracked_and_ignored():
    """`report curves`, `tsne` and `study report` write into figures/ by default: running the
    README's commands must not overwrite tracked files."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    outs = {p.default for words, cmd in _leaf_commands() for p in cmd.params
            if "--out" in p.opts and words in (("report", "curves"), ("tsne",), ("study", "report"))}
    assert {str(o) for o in outs} == {"figures"}
    git = lambda *a: subprocess.run(["git", *a], cwd=root, capture_output=True, text=True)  # noqa: E731
    assert git("ls-files", "figures").stdout == ""
    assert git("check-ignore", "-q", "figures/curves_mw.png").returncode == 0


def test_envs_condenses_a_plugins_long_reward_to_its_kind():
    from salctl.cli.envs import REWARD_WIDTH, _reward

    assert _reward({"task": "reach", "reward": "dense: minus the distance to the goal"}) == "dense"
    long = _reward({"task": "t", "reward": "a-very-long-reward-family-name"})
    assert len(long) == REWARD_WIDTH and long.endswith("…")
    assert _reward({"task": "reach-v3", "reward": "reach-v3 (Meta-World v2 reward)"}) == "its own"
