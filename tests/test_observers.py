"""Observers of a run (salctl.config.OBSERVER): clips while it trains (``train.video_every``) and
a TensorBoard log (``--tensorboard``). They change what a run shows and nothing of what it
computes: the same records, the same configuration hash, one procedure in the reports; the
TensorBoard log reads back as the database has it, and a resumed run logs each step once."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import sys
from pathlib import Path

import pytest

from salctl.config import OBSERVERS, RunConfig, config_dict_hash, results_config
from salctl.errors import SalctlError
from salctl.records import EpochRecord, TaskEpoch

REPO = Path(__file__).resolve().parents[1]
PAIR = "mw/reach-v3,fk/microwave"


# ---- the hash --------------------------------------------------------------------------------


def test_observer_fields_are_stored_but_leave_the_hash_as_it_was():
    assert OBSERVERS["train"] == {"video_every", "video_steps", "tensorboard", "stop_after_held"}
    base = RunConfig(tasks=("mw/reach-v3",))
    watched = dataclasses.replace(
        base, train=dataclasses.replace(base.train, video_every=3, video_steps=7, tensorboard="/tb"))
    assert watched.to_dict()["train"]["video_every"] == 3  # stored with the run
    assert watched.config_hash() == base.config_hash()
    # A config stored before these fields existed hashes as one stored now.
    old = base.to_dict()
    for name in OBSERVERS["train"]:
        del old["train"][name]
    assert config_dict_hash(old) == base.config_hash() == config_dict_hash(results_config(old))
    # What is not an observer still changes the hash.
    other = dataclasses.replace(base, train=dataclasses.replace(base.train, eval_episodes=3))
    assert other.config_hash() != base.config_hash()


def test_the_committed_study_databases_keep_their_hashes():
    """Sweeps find a study's runs by their stored hash: every stored hash must still be the hash
    of its stored configuration."""
    dbs = sorted((REPO / "docs" / "studies").glob("*/*.db"))
    assert dbs
    checked = 0
    for path in dbs:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            for config_json, stored in con.execute("SELECT config_json, config_hash FROM runs"):
                assert config_dict_hash(json.loads(config_json)) == stored, path
                checked += 1
        finally:
            con.close()
    assert checked > 0


def test_a_filmed_run_and_an_unfilmed_one_are_one_procedure():
    from salctl.reports.selection import procedure_config

    base = json.loads(RunConfig(tasks=("mw/reach-v3",), alignment="manual").to_json())
    filmed = json.loads(json.dumps(base))
    filmed["train"].update(video_every=2, tensorboard="tb")
    assert procedure_config(filmed) == procedure_config(base)
    assert "video_every" not in procedure_config(filmed)["train"]


def test_bad_video_settings_are_refused_in_one_line():
    from salctl.plan import plan_run

    cfg = RunConfig(tasks=("mw/reach-v3",), alignment="manual")
    for bad in ({"video_every": -1}, {"video_steps": 0}):
        with pytest.raises(SalctlError, match="train.video_every must not be negative"):
            plan_run(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **bad)), "cpu")


# ---- the TensorBoard sink --------------------------------------------------------------------


def _run_row(run_id="abc123", tasks=("mw/reach-v3", "fk/microwave"), steps=10) -> dict:
    cfg = RunConfig(tasks=tasks, alignment="manual", ratio="high-fk", seed=4)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, steps_per_epoch=steps))
    return {"run_id": run_id, "arch": "sal", "alignment": "manual", "ratio": "high-fk", "seed": 4,
            "tasks": list(tasks), "config": cfg.to_dict()}


def _record(epoch: int, rate: float) -> EpochRecord:
    tasks = tuple(TaskEpoch(task=k, successes=int(rate * 10), episodes=10, mean_return=100 * rate + i,
                            env_steps=10 * epoch, samples_updated=64 * epoch)
                  for i, k in enumerate(("mw/reach-v3", "fk/microwave")))
    return EpochRecord(epoch=epoch, env_steps=20 * epoch, gradient_steps=5 * epoch, wall_time_s=1.0,
                       shares={"mw": 0.3, "fk": 0.7}, tasks=tasks,
                       stats={"critic_loss": 1.0 / epoch, "alpha": 0.5})


def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    ea.Reload()
    return {tag: [(e.step, e.value) for e in ea.Scalars(tag)] for tag in ea.Tags()["scalars"]}


def test_the_log_is_named_by_procedure_and_seed_and_holds_every_series(tmp_path):
    from salctl.tensorboard import TensorBoardLog

    log = TensorBoardLog(tmp_path, _run_row())
    for e in (1, 2):
        log.epoch(_record(e, 0.1 * e))
    log.close()
    assert log.path.name == "High FK seed 4 abc123"
    got = _scalars(log.path)
    assert got["success/mw/reach-v3"] == [(10, pytest.approx(0.1)), (20, pytest.approx(0.2))]
    assert got["return/fk/microwave"] == [(10, pytest.approx(11.0)), (20, pytest.approx(21.0))]
    assert got["success/fk/mean"][-1] == (20, pytest.approx(0.2))
    assert got["return/mw/mean"][-1] == (20, pytest.approx(20.0))
    assert got["learner/critic_loss"] == [(10, 1.0), (20, 0.5)]
    assert got["samples/fk/microwave"][-1] == (20, 128.0)
    assert got["share/fk"][-1] == (20, pytest.approx(0.7))


def test_a_resumed_run_logs_each_step_once(tmp_path):
    from salctl.tensorboard import TensorBoardLog

    first = TensorBoardLog(tmp_path, _run_row())
    for e in (1, 2, 3):  # epochs 2 and 3 were logged, then the run died after checkpoint 1
        first.epoch(_record(e, 0.1))
    first.close()
    again = TensorBoardLog(tmp_path, _run_row(), resumed_at=10)
    for e in (2, 3):
        again.epoch(_record(e, 0.5))
    again.close()
    got = _scalars(again.path)["success/mw/reach-v3"]
    assert got == [(10, pytest.approx(0.1)), (20, pytest.approx(0.5)), (30, pytest.approx(0.5))]


def test_single_domain_logs_say_which_domain(tmp_path):
    from salctl.tensorboard import TensorBoardLog

    row = _run_row(tasks=("fk/microwave",))
    row["arch"] = row["config"]["arch"] = "single"
    log = TensorBoardLog(tmp_path, row)
    log.close()
    assert log.path.name == "Single domain fk seed 4 abc123"


def test_without_the_tensorboard_package_it_is_one_line(tmp_path, monkeypatch):
    from salctl.tensorboard import TensorBoardLog

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails
    with pytest.raises(SalctlError, match=r"pip install 'salctl\[tensorboard\]'"):
        TensorBoardLog(tmp_path, _run_row())


def test_an_unwritable_log_folder_is_one_line(tmp_path):
    from salctl.tensorboard import TensorBoardLog

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SalctlError, match="cannot write the TensorBoard log"):
        TensorBoardLog(blocker, _run_row())


def test_a_log_that_fails_to_write_says_so_once_and_the_run_goes_on(tmp_path):
    """A full disk under the log after it opened: one notice, then the log is written no more;
    the epochs before the failure stay readable, and nothing raises into the run."""
    from salctl.tensorboard import TensorBoardLog

    said: list[str] = []
    log = TensorBoardLog(tmp_path, _run_row(), notice=said.append)
    log.epoch(_record(1, 0.1))
    real = log._w.add_scalar

    def full(tag, value, step, *a, **kw):
        if step >= 20:
            raise OSError(28, "No space left on device")
        return real(tag, value, step, *a, **kw)

    log._w.add_scalar = full
    for e in (2, 3):
        log.epoch(_record(e, 0.5))
    log.close()
    assert len(said) == 1 and "\n" not in said[0]
    assert said[0].startswith(f"TensorBoard log {log.path} stopped at epoch 2 (OSError: ")
    assert "No space left on device" in said[0] and said[0].endswith("its records are in the database")
    assert _scalars(log.path)["success/mw/reach-v3"] == [(10, pytest.approx(0.1))]


# ---- a real run, filmed and logged -----------------------------------------------------------


def _epochs(cli, db: str, run_id: str) -> list[dict]:
    rows = json.loads(cli("runs", "show", run_id, "--db", db, "--json").out)["epochs"]
    for r in rows:
        r.pop("wall_time_s", None)
        r.pop("created_at", None)
    return rows


@pytest.mark.slow
def test_a_filmed_and_logged_run_has_the_records_of_a_plain_one(cli, tmp_path):
    from PIL import Image
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from salctl.render import headless_gl

    headless_gl()
    db, plain_db = str(tmp_path / "r.db"), str(tmp_path / "plain.db")
    common = ("train", "--config", "mini", "--tasks", PAIR, "--epochs", "2", "--device", "cpu",
              "--json")
    res = cli(*common, "--db", db, "--video-every", "2", "--tensorboard", str(tmp_path / "tb"))
    assert res.code == 0, res.err
    run_id = json.loads(res.out)["run_id"]
    res = cli(*common, "--db", plain_db)
    assert res.code == 0, res.err
    plain_id = json.loads(res.out)["run_id"]

    # The records are the plain run's: filming and logging change nothing of the training.
    assert _epochs(cli, db, run_id) == _epochs(cli, plain_db, plain_id)

    # The clips: the last epoch (2, a multiple of video_every), one per domain, listed.
    shown = json.loads(cli("runs", "show", run_id, "--db", db, "--json").out)
    clips = [a for a in shown["artifacts"] if a["kind"] == "video"]
    assert [(a["epoch"], a["meta"]["domain"]) for a in clips] == [(2, "mw"), (2, "fk")]
    assert shown["config"]["train"]["video_every"] == 2
    text = cli("runs", "show", run_id, "--db", db).out
    assert "video-0002-fk.mp4" in text and shown["run_dir"] in text.replace("\n", "")
    import imageio.v2 as imageio

    for a in clips:
        assert Path(a["path"]).name == f"video-0002-{a['meta']['domain']}.mp4"
        with imageio.get_reader(a["path"], format="FFMPEG") as reader:
            frames = [f for f in reader]
        assert len(frames) == a["meta"]["frames"] == 11  # 20 steps, every second, and the reset
        assert frames[0].std() > 20  # the scene, not a blank image

    # TensorBoard: one run named by its label and seed, the database's values at env steps.
    [folder] = (tmp_path / "tb").iterdir()
    assert folder.name == f"FK&MW(50-50) seed 0 {run_id}"
    ea = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    ea.Reload()
    for row in shown["epochs"]:
        for key, rec in row["tasks"].items():
            step = row["epoch"] * 20
            assert (step, pytest.approx(rec["success_rate"])) in [
                (e.step, e.value) for e in ea.Scalars(f"success/{key}")]
            assert (step, pytest.approx(rec["mean_return"], rel=1e-5)) in [
                (e.step, e.value) for e in ea.Scalars(f"return/{key}")]
    assert {t for t in ea.Tags()["scalars"] if t.startswith("learner/")} >= {
        "learner/critic_loss", "learner/actor_loss", "learner/alpha"}
    [image] = ea.Images("video/fk")
    assert image.step == 40 and image.encoded_image_string[:6] == b"GIF89a"
    import io

    with Image.open(io.BytesIO(image.encoded_image_string)) as gif:
        assert gif.n_frames == 11


def test_a_sweep_hands_its_tensorboard_folder_to_every_worker(cli, tmp_path, monkeypatch):
    import yaml

    from salctl import sweep as sw

    seen = {}

    def fake_local(todo, db, **kw):  # record what the workers would be started with
        seen.update(kw, todo=list(todo))
        return [sw.WorkerResult(r, 0) for r in todo]

    monkeypatch.setattr(sw, "run_local", fake_local)
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({"config": "mini", "tasks": "mw/reach-v3", "seed": [0, 1]}))
    monkeypatch.chdir(tmp_path)
    res = cli("sweep", str(spec), "--db", str(tmp_path / "r.db"), "--device", "cpu",
              "--tensorboard", "tb")
    assert res.code == 0, res.err
    assert len(seen["todo"]) == 2 and seen["tensorboard"] == str(tmp_path / "tb")
    argv = sw.worker_argv("r1", "r.db", "cpu", 60.0, tensorboard=seen["tensorboard"])
    assert argv[-2:] == ["--tensorboard", str(tmp_path / "tb")]
    assert "--tensorboard" not in sw.worker_argv("r1", "r.db", "cpu", 60.0)
