"""The training loop on a fake domain (fast) and on the real ones (one mini run)."""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import toy_domain

from salctl.alignments import Alignment
from salctl.buffers import FIELDS
from salctl.checkpoints import CHUNK_DIR, disk_rows_bound, read_manifest
from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.observers import run_observers
from salctl.plan import plan_run
from salctl.training import Trainer, TrainingDiverged, checkpoints

TOY_KEYS = tuple(f"toy/{t}" for t in toy_domain.TASKS)


@pytest.fixture(autouse=True)
def toy(monkeypatch):
    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)


def toy_config(**train) -> RunConfig:
    return RunConfig(
        arch="sal", alignment="toy", ratio="50-50", tasks=TOY_KEYS, seed=3, preset="test",
        net=NetConfig(translation_hidden=(16,), latent_dim=16, trunk_hidden=(16,), head_hidden=(16,), critic_hidden=(16,)),
        sac=SACConfig(batch_size=24),
        train=TrainConfig(**{
            "epochs": 3, "steps_per_epoch": 12, "warmup_steps": 6, "buffer_capacity": 20,
            "eval_episodes": 2, "max_episode_steps": 5, "latent_states": 3, **train,
        }),
    )


ALIGN = Alignment("toy", "mem", {"toy/left": 0, "toy/right": 1, "toy/up": 1})


def run(cfg, tmp_path, name, settings=None, **kw):
    trainer = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / name, settings=settings)
    trainer.resume()
    records, artifacts = [], []
    trainer.run(on_epoch=records.append, on_artifact=lambda *a: artifacts.append(a),
                observers=run_observers(), **kw)
    return trainer, records, artifacts


def test_counters_and_records(tmp_path):
    cfg = toy_config()
    trainer, records, artifacts = run(cfg, tmp_path, "a")
    assert [r.epoch for r in records] == [1, 2, 3]
    t = cfg.train
    # Env steps per task: 12 per epoch; updates start once 6 warm-up steps are taken.
    assert [r.env_steps for r in records] == [36, 72, 108]
    assert [r.gradient_steps for r in records] == [7, 19, 31]
    for r in records:
        assert [x.task for x in r.tasks] == list(TOY_KEYS)
        assert all(x.episodes == t.eval_episodes for x in r.tasks)
        # 24 samples per step split evenly over three tasks: 8 each.
        assert all(x.samples_updated == 8 * r.gradient_steps for x in r.tasks)
        assert r.shares == {"toy": 1.0}
        assert set(r.stats) >= {"critic_loss", "actor_loss", "alpha"}
    # Latents at the first and the last epoch only, one row per kept state.
    assert [a[0] for a in artifacts] == [1, 3]
    lat = np.load(artifacts[0][2])
    assert lat["trunk"].shape == (9, 16) and list(lat["task"][:3]) == ["toy/left"] * 3
    assert len(checkpoints(tmp_path / "a")) == 2  # newest and one to fall back on


def test_an_epochs_wall_time_includes_its_inline_evaluation(tmp_path, monkeypatch):
    """``wall_time_s`` is training plus the evaluation run in the training process: an
    evaluation made to take 0.3 s shows in every epoch's record."""
    import time

    import salctl.evaluation as evaluation

    real = evaluation.evaluate_units

    def slow(*a, **k):
        time.sleep(0.3)
        return real(*a, **k)

    monkeypatch.setattr(evaluation, "evaluate_units", slow)
    trainer, records, _ = run(toy_config(), tmp_path, "a")
    for rec, tm in zip(records, trainer.epoch_timings, strict=True):
        assert tm["evaluation"] >= 0.3
        assert rec.wall_time_s >= tm["evaluation"]


def test_same_seed_same_metrics_and_other_seed_differs(tmp_path):
    _, a, _ = run(toy_config(), tmp_path, "a")
    _, b, _ = run(toy_config(), tmp_path, "b")
    _, c, _ = run(dataclasses.replace(toy_config(), seed=4), tmp_path, "c")
    strip = lambda recs: [dataclasses.replace(r, wall_time_s=0.0) for r in recs]  # noqa: E731
    assert strip(a) == strip(b)
    assert strip(a) != strip(c)


def test_resume_equals_an_uninterrupted_run(tmp_path):
    cfg = toy_config()
    _, full, _ = run(cfg, tmp_path, "full")
    # Stop a 3-epoch run after epoch 1, as a killed worker would, then resume it.
    class Stop(Exception):
        pass

    def stop_after_first(rec):
        first.append(rec)
        if rec.epoch == 1:
            trainer.save_checkpoint()
            raise Stop

    first = []
    trainer = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "cut")
    with pytest.raises(Stop):
        trainer.run(on_epoch=stop_after_first)
    resumed = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "cut")
    assert resumed.resume().name == "checkpoint-0001.pt"
    rest = []
    resumed.run(on_epoch=rest.append)
    strip = lambda recs: [dataclasses.replace(r, wall_time_s=0.0) for r in recs]  # noqa: E731
    assert strip(first + rest) == strip(full)


def test_truncated_checkpoint_falls_back_to_the_previous_one(tmp_path, caplog):
    trainer, records, _ = run(toy_config(), tmp_path, "a")
    newest = checkpoints(tmp_path / "a")[-1]
    newest.write_bytes(newest.read_bytes()[:100])
    again = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "a")
    assert again.resume().name == "checkpoint-0002.pt" and again.epoch == 2
    assert "checkpoint-0003.pt is unreadable" in caplog.text


def test_nan_in_training_stops_with_a_clear_error(tmp_path, monkeypatch):
    from salctl.sac import MultiTaskSAC

    real = MultiTaskSAC.update

    def poisoned(self, batches):
        stats = real(self, batches)
        if self.updates > 10:
            stats["critic_loss"] = math.nan
        return stats

    monkeypatch.setattr(MultiTaskSAC, "update", poisoned)
    records = []
    trainer = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "a")
    with pytest.raises(TrainingDiverged, match=r"training diverged at epoch 2, gradient step 11: critic_loss is nan"):
        trainer.run(on_epoch=records.append)
    assert [r.epoch for r in records] == [1]


# ---------------------------------------------------------------- incremental checkpoints

WRAP = dict(epochs=6, steps_per_epoch=5, warmup_steps=5)
"""Five adds per task per epoch: a capacity of 7 wraps in the second epoch, one of 4 in the
first, and every epoch's chunk then holds more adds than the ring keeps."""


def strip(recs):
    return [dataclasses.replace(r, wall_time_s=0.0) for r in recs]


def assert_same_buffers(a: Trainer, b: Trainer) -> None:
    for d, x in a.buffers.items():
        y = b.buffers[d]
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f), err_msg=f"{d} {f}")
        sx, sy = x.state_dict(storage=False), y.state_dict(storage=False)
        for k in ("pos", "size", "added"):
            np.testing.assert_array_equal(sx[k], sy[k], err_msg=f"{d} {k}")
        assert sx["rng"] == sy["rng"]


def chunk_files(run_dir) -> set[str]:
    return {p.name for p in (run_dir / CHUNK_DIR).iterdir()}


def listed_chunks(run_dir) -> set[str]:
    """Chunk files the run directory's checkpoints list."""
    out = set()
    for ck in checkpoints(run_dir):
        for records in read_manifest(ck)["domains"].values():
            out.update(r["file"] for r in records)
    return out


def stop_after(trainer: Trainer, epoch: int, into: list):
    """An ``on_epoch`` that checkpoints ``epoch`` and then stops the run, as a killed worker."""

    def on_epoch(rec):
        into.append(rec)
        if rec.epoch == epoch:
            trainer.save_checkpoint()
            raise Stop

    return on_epoch


class Stop(Exception):
    pass


_REFERENCE: dict[int, tuple] = {}


def reference(tmp_path_factory, capacity: int) -> tuple[Trainer, list]:
    """The uninterrupted `WRAP` run of this capacity (trainer, records), run once per module."""
    if capacity not in _REFERENCE:
        with pytest.MonkeyPatch.context() as mp:
            mp.setitem(DOMAINS, "toy", toy_domain.DOMAIN)
            trainer, recs, _ = run(toy_config(**WRAP, buffer_capacity=capacity),
                                   tmp_path_factory.mktemp("reference"), f"full-{capacity}")
        _REFERENCE[capacity] = trainer, recs
    return _REFERENCE[capacity]


@pytest.mark.parametrize("capacity", [7, 4])
def test_resume_mid_run_across_wrap_around_equals_an_uninterrupted_run(
    tmp_path, tmp_path_factory, capacity
):
    cfg = toy_config(**WRAP, buffer_capacity=capacity)
    full, full_recs = reference(tmp_path_factory, capacity)
    first: list = []
    cut = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "cut")
    with pytest.raises(Stop):
        cut.run(on_epoch=stop_after(cut, 3, first))
    resumed = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "cut")
    assert resumed.resume().name == "checkpoint-0003.pt"
    assert_same_buffers(resumed, cut)  # storage, positions, counters and generator, exactly
    # The checkpoint holds the small state only; the transitions are in chunk files.
    state = torch.load(tmp_path / "cut" / "checkpoint-0003.pt", weights_only=False)
    assert not set(FIELDS) & set(state["buffers"]["toy"])
    rest = resumed.run(on_epoch=lambda r: None)
    assert strip(first + rest) == strip(full_recs)
    assert_same_buffers(resumed, full)

    # Each checkpoint wrote one chunk of one epoch's adds (the last ``capacity`` of them).
    run_dir = tmp_path / "cut"
    rows = min(5, capacity)
    for ck in checkpoints(run_dir):
        newest = read_manifest(ck)["domains"]["toy"][-1]
        held = [b - a for a, b in zip(newest["start"], newest["stop"], strict=True)]
        assert held == [rows] * 3
    # Bounded disk: only chunks a kept checkpoint lists, and no more rows than the bound.
    assert chunk_files(run_dir) == listed_chunks(run_dir)
    manifests = [read_manifest(ck)["domains"]["toy"] for ck in checkpoints(run_dir)]
    on_disk = {r["file"]: r["stop"][0] - r["start"][0] for m in manifests for r in m}
    assert capacity <= sum(on_disk.values()) <= disk_rows_bound(capacity, 5)


@pytest.mark.parametrize("damage", ["cut", "flip", "delete"])
def test_a_damaged_newest_chunk_falls_back_to_the_previous_checkpoint(
    tmp_path, tmp_path_factory, damage
):
    cfg = toy_config(**WRAP, buffer_capacity=7)
    full, full_recs = reference(tmp_path_factory, 7)
    run(cfg, tmp_path, "a")
    chunk = max((tmp_path / "a" / CHUNK_DIR).glob("*.chunk"))
    assert chunk.name == "toy-000006.chunk"
    data = chunk.read_bytes()
    if damage == "cut":
        chunk.write_bytes(data[: len(data) // 3])
    elif damage == "flip":
        chunk.write_bytes(data[:-7] + bytes([data[-7] ^ 1]) + data[-6:])
    else:
        chunk.unlink()
    notices: list[str] = []
    again = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "a")
    assert again.resume(notices.append).name == "checkpoint-0005.pt" and again.epoch == 5
    why = {"cut": f"is cut short, {len(data) // 3} of {len(data)} bytes",
           "flip": "fails its SHA-256 check: altered or corrupt", "delete": "is missing"}[damage]
    assert notices == [
        f"checkpoint checkpoint-0006.pt is unreadable (replay chunk replay/{chunk.name} {why}); "
        "falling back to the previous one"
    ]
    rest = again.run(on_epoch=lambda r: None)
    assert strip(rest) == strip(full_recs[5:])
    assert_same_buffers(again, full)
    # The damaged chunk is replaced: the newest checkpoint loads, and every file is listed.
    assert chunk_files(tmp_path / "a") == listed_chunks(tmp_path / "a")
    notices.clear()
    last = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "a")
    assert last.resume(notices.append).name == "checkpoint-0006.pt" and notices == []
    assert_same_buffers(last, full)


@pytest.mark.parametrize("copies", ["1", "2"])
def test_a_damaged_chunk_both_checkpoints_share_is_read_from_its_copy_when_there_is_one(
    tmp_path, tmp_path_factory, copies
):
    from salctl.checkpoints import COPY_DIR
    from salctl.settings import Settings

    settings = Settings(replay_copies=int(copies))
    cfg = toy_config(**WRAP, buffer_capacity=7)
    full, full_recs = reference(tmp_path_factory, 7)
    run(cfg, tmp_path, "a", settings)
    run_dir = tmp_path / "a"
    older, newest = (read_manifest(ck)["domains"]["toy"] for ck in checkpoints(run_dir))
    shared = sorted({r["file"] for r in older} & {r["file"] for r in newest})
    assert shared
    chunk = run_dir / CHUNK_DIR / shared[0]
    data = chunk.read_bytes()
    chunk.write_bytes(data[:-7] + bytes([data[-7] ^ 1]) + data[-6:])
    again = Trainer(plan_run(cfg, "cpu", ALIGN.ids), run_dir, settings=settings)
    if copies == "1":  # no checkpoint left to read: the caller refuses without --restart
        assert again.resume() is None
        assert not (run_dir / COPY_DIR).exists()
        return
    assert sorted(p.name for p in (run_dir / COPY_DIR).iterdir()) == sorted(chunk_files(run_dir))
    assert again.resume().name == "checkpoint-0006.pt"
    assert_same_buffers(again, full)


KILL_CHILD = r"""
import json, os, signal, sys
from pathlib import Path

sys.path.insert(0, sys.argv[1])
import toy_domain
from salctl.envs.registry import DOMAINS

DOMAINS["toy"] = toy_domain.DOMAIN
import test_training as tt
from salctl.training import Trainer

run_dir, where, epoch = Path(sys.argv[2]), sys.argv[3], int(sys.argv[4])
cfg = tt.toy_config(**json.loads(sys.argv[5]))
real_replace, real_fsync, real_save = os.replace, os.fsync, Trainer.save_checkpoint


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def replace(src, dst):
    if where == "checkpoint" and str(src).endswith(".pt.tmp"):
        die()  # chunks renamed, the checkpoint's temp file complete, not renamed
    real_replace(src, dst)
    if where == "prune" and str(dst).endswith(".pt"):
        die()  # the new checkpoint renamed, nothing pruned


def fsync(fd):
    if where == "chunk" and os.readlink(f"/proc/self/fd/{fd}").endswith(".chunk.tmp"):
        os.ftruncate(fd, os.fstat(fd).st_size // 2)  # half a chunk reached the disk
        die()
    real_fsync(fd)


def save(self):
    if self.epoch == epoch:
        os.replace, os.fsync = replace, fsync
    return real_save(self)


Trainer.save_checkpoint = save
Trainer(tt.plan_run(cfg, "cpu", tt.ALIGN.ids), run_dir).run()
"""


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/fd")
@pytest.mark.parametrize(("where", "resumes_from"), [
    ("chunk", "checkpoint-0003.pt"),
    ("checkpoint", "checkpoint-0003.pt"),
    ("prune", "checkpoint-0004.pt"),
])
def test_a_process_killed_during_a_checkpoint_leaves_a_resumable_run(
    tmp_path, tmp_path_factory, where, resumes_from
):
    train = {**WRAP, "buffer_capacity": 7}
    cfg = toy_config(**train)
    full, full_recs = reference(tmp_path_factory, 7)
    run_dir = tmp_path / "killed"
    proc = subprocess.run(
        [sys.executable, "-c", KILL_CHILD, str(Path(__file__).parent), str(run_dir), where, "4",
         json.dumps(train)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = chunk_files(run_dir) | {p.name for p in run_dir.iterdir()}
    assert {"chunk": ".toy-000004.chunk.tmp", "checkpoint": "checkpoint-0004.pt.tmp",
            "prune": "checkpoint-0002.pt"}[where] in left
    notices: list[str] = []
    resumed = Trainer(plan_run(cfg, "cpu", ALIGN.ids), run_dir)
    assert resumed.resume(notices.append).name == resumes_from and notices == []
    rest = resumed.run(on_epoch=lambda r: None)
    assert strip(rest) == strip(full_recs[resumed.epoch - len(rest):])
    assert_same_buffers(resumed, full)
    # Nothing of the killed write is left behind.
    assert [p.name for p in checkpoints(run_dir)] == ["checkpoint-0005.pt", "checkpoint-0006.pt"]
    assert not list(run_dir.glob("*.tmp"))
    assert chunk_files(run_dir) == listed_chunks(run_dir)


def test_a_checkpoint_with_its_buffers_inside_still_resumes(tmp_path, tmp_path_factory):
    """Format 1 checkpoints (the buffers' storage in the file) load; the next checkpoint writes
    their stored transitions as one chunk."""
    cfg = toy_config(**WRAP, buffer_capacity=7)
    full, full_recs = reference(tmp_path_factory, 7)
    first: list = []
    cut = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "old")
    with pytest.raises(Stop):
        cut.run(on_epoch=stop_after(cut, 3, first))
    state = cut.state_dict()
    state.update(format=1, buffers={d: b.state_dict() for d, b in cut.buffers.items()})
    state.pop("replay")
    old = tmp_path / "old"  # as an older salctl left it: no chunk files, no checksum files
    for p in [*checkpoints(old), *old.glob("*.sha256"), *(old / CHUNK_DIR).iterdir()]:
        p.unlink()
    torch.save(state, tmp_path / "old" / "checkpoint-0003.pt")
    resumed = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / "old")
    assert resumed.resume().name == "checkpoint-0003.pt"
    rest = resumed.run(on_epoch=lambda r: None)
    assert strip(first + rest) == strip(full_recs)
    assert_same_buffers(resumed, full)
    base = read_manifest(checkpoints(tmp_path / "old")[0])["domains"]["toy"][0]
    assert base["stop"][0] - base["start"][0] == 7  # the whole ring, once


@pytest.mark.slow
@pytest.mark.parametrize("collector, other", [("parallel", "inline"), ("decoupled", "parallel")])
def test_worker_collectors_are_deterministic_and_resume_exactly(tmp_path, collector, other):
    """``train.collector: parallel`` and ``decoupled`` on the real simulators: a run stopped
    after its first epoch and resumed ends as an uninterrupted one (its first epoch, rerun,
    equal too), and each is a different run from the collector before it (``parallel``: its
    gradient steps overlap the simulators; ``decoupled``: the workers act with noise of their
    own)."""
    from salctl.presets import PRESETS, make_config

    base = make_config(PRESETS["mini"], tasks=("mw/reach-v3", "mw/push-v3", "fk/microwave"))
    cfg = dataclasses.replace(base, train=dataclasses.replace(
        base.train, collector=collector, workers=2))
    strip = lambda recs: [dataclasses.replace(r, wall_time_s=0.0) for r in recs]  # noqa: E731

    full = strip(Trainer(plan_run(cfg, "cpu"), tmp_path / "full").run())
    assert full[-1].gradient_steps > 0

    class Stop(Exception):
        pass

    def stop_after_first(rec):
        first.append(rec)
        trainer.save_checkpoint()
        raise Stop

    first = []
    trainer = Trainer(plan_run(cfg, "cpu"), tmp_path / "cut")
    with pytest.raises(Stop):
        trainer.run(on_epoch=stop_after_first)
    resumed = Trainer(plan_run(cfg, "cpu"), tmp_path / "cut")
    assert resumed.resume().name == "checkpoint-0001.pt"
    assert strip(first + resumed.run()) == full
    before = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, collector=other))
    earlier = strip(Trainer(plan_run(before, "cpu"), tmp_path / other).run())
    assert [r.stats for r in earlier] != [r.stats for r in full]


def _stored_run(tmp_path, cfg=None):
    """A toy run trained to its end through the database, then marked failed (as a killed
    worker's run reads to the next one), with its run directory."""
    from salctl.db import ResultsDB
    from salctl.launch import create_run, execute_run
    from salctl.status import RunStatus

    tmp_path.mkdir(parents=True, exist_ok=True)
    db = ResultsDB(str(tmp_path / "r.db"))
    run_id = create_run(db, plan_run(cfg or toy_config(), "cpu", ALIGN.ids), tmp_path / "runs")
    execute_run(db, run_id)
    db.finish_run(run_id, RunStatus.FAILED, error="killed")
    return db, run_id, Path(db.get_run(run_id)["run_dir"])


def _files(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def test_an_intact_checkpoint_that_fails_to_load_fails_the_resume_and_changes_nothing(tmp_path, monkeypatch):
    from salctl.errors import SalctlError
    from salctl.launch import execute_run

    db, run_id, run_dir = _stored_run(tmp_path)
    files, rows = _files(run_dir), db.run_epochs(run_id)

    def out_of_memory(*a, **k):
        raise RuntimeError("CUDA out of memory. Tried to allocate 2.00 GiB")

    monkeypatch.setattr(torch, "load", out_of_memory)
    with pytest.raises(SalctlError, match=r"^checkpoint checkpoint-0003\.pt is intact but could not be "
                                          r"loaded \(RuntimeError: CUDA out of memory\. .*nothing was changed"):
        execute_run(db, run_id, force=True)
    assert _files(run_dir) == files and db.run_epochs(run_id) == rows
    db.close()


def test_a_run_with_no_readable_checkpoint_is_restarted_only_when_asked(tmp_path):
    from salctl.errors import SalctlError
    from salctl.launch import execute_run

    db, run_id, run_dir = _stored_run(tmp_path)
    rows = db.run_epochs(run_id)
    for ckpt in checkpoints(run_dir):  # altered in place: same length, one byte changed
        data = bytearray(ckpt.read_bytes())
        data[len(data) // 2] ^= 0xFF
        ckpt.write_bytes(bytes(data))
    files = _files(run_dir)
    with pytest.raises(SalctlError, match=rf"^run {run_id} has 3 recorded epoch\(s\) but no readable "
                                          rf"checkpoint; nothing was changed\. `salctl runs resume {run_id} --restart`"):
        execute_run(db, run_id, force=True)
    assert _files(run_dir) == files and db.run_epochs(run_id) == rows
    execute_run(db, run_id, force=True, restart=True)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rs]  # noqa: E731
    assert strip(db.run_epochs(run_id)) == strip(rows)  # trained again, the same epochs
    db.close()


def test_a_run_stopped_between_its_first_record_and_first_checkpoint_resumes_by_itself(
        tmp_path, monkeypatch):
    """The record goes first and the checkpoint after it: a run stopped in between (a full
    disk at its first checkpoint, a kill) has one epoch recorded and no checkpoint. Its resume
    recomputes that epoch, without --restart, to the rows it had."""
    import shutil

    from salctl.errors import SalctlError
    from salctl.launch import execute_run

    cfg = dataclasses.replace(toy_config(), train=dataclasses.replace(toy_config().train, epochs=1))
    db, run_id, run_dir = _stored_run(tmp_path, cfg)
    rows = db.run_epochs(run_id)
    shutil.rmtree(run_dir)
    notices = []
    execute_run(db, run_id, force=True, on_notice=notices.append)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rs]  # noqa: E731
    assert strip(db.run_epochs(run_id)) == strip(rows)
    assert any("removed 1 epoch(s)" in n for n in notices)
    # Two recorded epochs without a checkpoint are more than that window: refused.
    db2, run2, dir2 = _stored_run(tmp_path / "two", dataclasses.replace(
        cfg, train=dataclasses.replace(cfg.train, epochs=2)))
    shutil.rmtree(dir2)
    with pytest.raises(SalctlError, match="has 2 recorded epoch"):
        execute_run(db2, run2, force=True)
    db.close()
    db2.close()


def test_an_altered_checkpoint_of_the_same_length_falls_back(tmp_path, caplog):
    trainer, records, _ = run(toy_config(), tmp_path, "a")
    newest = checkpoints(tmp_path / "a")[-1]
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    newest.write_bytes(bytes(data))
    again = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "a")
    assert again.resume().name == "checkpoint-0002.pt"
    assert "checkpoint-0003.pt is unreadable (altered: its checksum differs)" in caplog.text


@pytest.mark.slow
def test_a_decoupled_run_resumed_on_a_machine_with_other_cores_keeps_its_worker_count(
        tmp_path, monkeypatch):
    """``workers: 0`` is one worker per core; a run started on 2 cores and resumed where
    there is 1 goes on with the 2 workers it started with (recorded in its checkpoints), and
    ends as the uninterrupted run."""
    import os

    from salctl.presets import PRESETS, make_config

    base = make_config(PRESETS["mini"], tasks=("mw/reach-v3", "mw/push-v3", "fk/microwave"))
    cfg = dataclasses.replace(base, train=dataclasses.replace(
        base.train, collector="decoupled", workers=0))
    strip = lambda recs: [dataclasses.replace(r, wall_time_s=0.0) for r in recs]  # noqa: E731
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    full = strip(Trainer(plan_run(cfg, "cpu"), tmp_path / "full").run())
    first: list = []
    cut = Trainer(plan_run(cfg, "cpu"), tmp_path / "cut")
    with pytest.raises(Stop):
        cut.run(on_epoch=stop_after(cut, 1, first))
    assert cut.collector_workers == 2
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    resumed = Trainer(plan_run(cfg, "cpu"), tmp_path / "cut")
    resumed.resume()
    assert strip(first + resumed.run()) == full
    assert resumed.collector_workers == 2  # its pool had 2 workers, not this machine's 1
    assert torch.load(checkpoints(tmp_path / "cut")[-1], weights_only=False)["collector_workers"] == 2


def test_a_full_disk_during_a_checkpoint_keeps_the_last_one_and_the_run_resumes_equal(tmp_path, monkeypatch):
    import errno

    from salctl.errors import SalctlError

    _, clean, _ = run(toy_config(), tmp_path, "clean")
    trainer = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "a")
    records = []
    real_save = torch.save

    def full_at_epoch_2(obj, f, *a, **k):
        if trainer.epoch == 2:
            f.write(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", full_at_epoch_2)
    with pytest.raises(SalctlError, match=r"^checkpoint of epoch 2 not written \(No space left on device\); "
                                          r"the run resumes from checkpoint-0001\.pt once the disk has room$"):
        trainer.run(on_epoch=records.append)
    run_dir = tmp_path / "a"
    assert [p.name for p in checkpoints(run_dir)] == ["checkpoint-0001.pt"]
    assert not [p for p in run_dir.rglob("*.tmp")]
    monkeypatch.setattr(torch, "save", real_save)
    again = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), run_dir)
    assert again.resume().name == "checkpoint-0001.pt"
    rest = []
    again.run(on_epoch=rest.append)
    assert strip([records[0], *rest]) == strip(clean)


@pytest.mark.slow
@pytest.mark.parametrize("train, want", [
    ({"max_episode_steps": 0}, 7),  # the domain's own
    ({"max_episode_steps": 5}, 5),  # every domain's, set by the run
    ({"max_episode_steps": 0, "episode_steps": {"toy": 4}}, 4),  # this domain's, set by the run
    ({"max_episode_steps": 5, "episode_steps": {"toy": 4}}, 4),
])
def test_every_environment_takes_the_domains_episode_length(monkeypatch, tmp_path, train, want):
    """Training and evaluation environments (inline and in workers) end their episodes at the
    domain's own length unless the run overrides it (Fetch declares 50 steps and ran 500)."""
    from salctl.envs.collector import ParallelCollector

    monkeypatch.setitem(DOMAINS, "toy", dataclasses.replace(toy_domain.DOMAIN, max_episode_steps=7))
    plan = plan_run(toy_config(**train), "cpu", ALIGN.ids)
    assert [d.max_episode_steps for d in plan.domains] == [want]
    trainer = Trainer(plan, tmp_path / "a")
    try:
        trainer._open_envs()
        assert {e.limit for e in trainer._collector._envs["toy"]._env.envs} == {want}
        assert {e.limit for e in trainer._evaluator._envs.values()} == {want}
    finally:
        trainer.close()
    # A worker collector (a process of its own, so a registered domain) takes the length too.
    coll = ParallelCollector({"mw": ["reach-v3"]}, {"mw": (39, 4)}, 0, 1, {"mw": want})
    try:
        coll.reset({"mw": 0})
        ends = []
        for k in range(2 * want):
            coll.step_async({"mw": np.zeros((1, 4), np.float32)})
            if coll.step_wait()["mw"].truncated[0]:
                ends.append(k + 1)
        assert ends == [want, 2 * want]
    finally:
        coll.close()


def test_the_paper_presets_leave_each_domain_its_own_episode_length():
    from salctl.plan import episode_length
    from salctl.presets import PRESETS

    short = dataclasses.replace(toy_domain.DOMAIN, max_episode_steps=50)  # as Fetch declares
    for name in ("paper", "paper-proto"):
        t = PRESETS[name].train
        assert t.max_episode_steps == 0 and not t.episode_steps
        with pytest.MonkeyPatch.context() as mp:
            mp.setitem(DOMAINS, "toy", short)
            assert episode_length(t, "toy") == 50
        assert episode_length(t, "mw") == episode_length(t, "fk") == 500


def test_a_checkpoint_written_before_a_config_field_existed_loads(tmp_path):
    """Its stored config lacks the field; read as the database reads it, it is the run's."""
    old = toy_config().to_dict()
    del old["reward_versions"], old["train"]["ratio_ramp_steps"], old["train"]["episode_steps"]
    cfg = RunConfig.from_dict(old)  # what `salctl runs resume` trains: the legacy values
    trainer, _, _ = run(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, epochs=1)),
                        tmp_path, "a")
    state = trainer.state_dict()
    state["config"] = {**old, "train": {**old["train"], "epochs": 1}}
    again = Trainer(plan_run(RunConfig.from_dict(state["config"]), "cpu", ALIGN.ids), tmp_path / "a")
    again.load_state_dict(state)
    assert again.epoch == 1
    other = Trainer(plan_run(toy_config(epochs=1), "cpu", ALIGN.ids), tmp_path / "a")
    with pytest.raises(SalctlError, match="another configuration"):
        other.load_state_dict(state)  # today's defaults are another configuration


def _solved(monkeypatch, tasks: set[str]) -> None:
    """The toy's ``tasks`` report success at every step; the others as the toy judges them."""
    make = toy_domain.make_task_env

    class Solved(gym.Wrapper):
        def step(self, action):
            obs, reward, term, trunc, info = self.env.step(action)
            return obs, reward, term, trunc, {**info, "success": 1.0}

    monkeypatch.setattr(toy_domain, "make_task_env",
                        lambda task, seed, max_episode_steps: (
                            Solved(make(task, seed, max_episode_steps)) if task in tasks
                            else make(task, seed, max_episode_steps)))


def test_a_run_whose_tasks_hold_90_percent_stops_after_that_many_evaluations(tmp_path, monkeypatch):
    _solved(monkeypatch, set(toy_domain.TASKS))
    trainer, records, _ = run(toy_config(epochs=5, stop_after_held=2), tmp_path, "a")
    assert [r.epoch for r in records] == [1, 2] and trainer.epoch == 2
    assert all(x.success_rate == 1.0 for r in records for x in r.tasks)
    # The rule holds across a resume: the count is in the checkpoint.
    trainer = Trainer(plan_run(toy_config(epochs=5, stop_after_held=2), "cpu", ALIGN.ids),
                      tmp_path / "a")
    trainer.resume()
    assert trainer.held == 2 and trainer.held_out
    assert trainer.run() == []


def test_a_run_stops_early_only_when_every_task_holds(tmp_path, monkeypatch):
    _solved(monkeypatch, {"left", "right"})  # "up" judged by the toy: out of reach in 5 steps
    _, records, _ = run(toy_config(epochs=4, stop_after_held=1), tmp_path, "a")
    assert [r.epoch for r in records] == [1, 2, 3, 4]
    assert [x.success_rate for x in records[-1].tasks] == [1.0, 1.0, 0.0]


def test_the_stopping_rule_is_recorded_and_leaves_the_hash():
    stopped, full = toy_config(stop_after_held=2), toy_config()
    assert stopped.config_hash() == full.config_hash()
    assert RunConfig.from_dict(json.loads(stopped.to_json())).train.stop_after_held == 2


def test_progress_is_sent_about_fifty_times_an_epoch_with_its_rates():
    from salctl.records import Progress

    sent = [p for step in range(1000)
            if (p := Progress.of_step(3, 8, step, 1000, 20, 2 * (step + 1), 4.0)) is not None]
    assert len(sent) == 50 and [p.step for p in sent[:2]] == [20, 40] and sent[-1].step == 1000
    assert (sent[0].env_steps_per_s, sent[0].updates_per_s, sent[0].phase) == (100.0, 10.0, "train")
    assert len([s for s in range(7) if Progress.of_step(1, 1, s, 7, 1, 1, 1.0)]) == 7  # short epochs
    end = Progress.of_end(3, 8, 1000, "done", 0.5)
    assert (end.step, end.steps, end.mean_success, end.phase) == (1000, 1000, 0.5, "done")
