"""One checkpoint manager (salctl.checkpoints.CheckpointManager) and one fallback policy: a
resumed run, a render and the inference probes all pass over a damaged newest checkpoint to
the one before it, and all stop at an intact one they cannot load."""

from __future__ import annotations

from pathlib import Path

import pytest
import toy_domain
from test_training import ALIGN, run, toy_config

from salctl.checkpoints import CheckpointManager, Damaged, read_checkpoint
from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.plan import plan_run
from salctl.training import Trainer


@pytest.fixture(autouse=True)
def toy(monkeypatch):
    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A 3-epoch toy run's directory: checkpoints of epochs 2 and 3."""
    root = tmp_path_factory.mktemp("ckpt")
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(DOMAINS, "toy", toy_domain.DOMAIN)
        run(toy_config(), root, "a")
    return root / "a"


def _damage(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same length, one byte altered: its checksum tells
    path.write_bytes(bytes(data))


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_the_manager_lists_and_reads_what_the_loop_wrote(trained):
    manager = CheckpointManager(trained)
    assert sorted(manager.epochs()) == [2, 3]
    state = manager.read(3)
    assert state["epoch"] == 3
    path, got = manager.newest()
    assert path.name == "checkpoint-0003.pt" and got["epoch"] == 3


def test_resume_render_and_probe_fall_back_alike_past_a_damaged_checkpoint(trained, tmp_path):
    from salctl.infer.probe import load_actor
    from salctl.render.films import _policy

    run_dir = _copy(trained, tmp_path / "run")
    _damage(run_dir / "checkpoint-0003.pt")
    with pytest.raises(Damaged):
        read_checkpoint(run_dir / "checkpoint-0003.pt")
    cfg = toy_config()
    plan = plan_run(cfg, "cpu", ALIGN.ids)

    said: dict[str, list[str]] = {"resume": [], "render": [], "probe": []}
    trainer = Trainer(plan, run_dir)
    assert trainer.resume(said["resume"].append).name == "checkpoint-0002.pt"
    assert trainer.epoch == 2
    actor, epoch = _policy("r1", run_dir, "latest", None, plan, said["render"].append)
    assert epoch == 2
    _, _, name = load_actor(run_dir, cfg, ALIGN.ids, said["probe"].append)
    assert name == "checkpoint-0002.pt"
    # One policy, one message: each reader said the same of the same file.
    assert said["resume"] == said["render"] == said["probe"] == [
        "checkpoint checkpoint-0003.pt is unreadable (altered: its checksum differs); "
        "falling back to the previous one"]
    # The render's actor is the resumed learner's: the same checkpoint's weights.
    ref = trainer.learner.actor.state_dict()
    assert all((v.cpu() == ref[k].cpu()).all() for k, v in actor.state_dict().items())


def test_an_epoch_asked_by_number_does_not_fall_back(trained, tmp_path):
    from salctl.render.films import _policy

    run_dir = _copy(trained, tmp_path / "run")
    _damage(run_dir / "checkpoint-0003.pt")
    plan = plan_run(toy_config(), "cpu", ALIGN.ids)
    with pytest.raises(SalctlError, match=r"checkpoint-0003\.pt of run r1 is damaged .*pass another --epoch"):
        _policy("r1", run_dir, 3, None, plan, None)
    assert _policy("r1", run_dir, 2, None, plan, None)[1] == 2


def test_every_checkpoint_damaged_is_none_for_every_reader(trained, tmp_path):
    from salctl.infer.probe import load_actor
    from salctl.render.films import _policy

    run_dir = _copy(trained, tmp_path / "run")
    for p in CheckpointManager(run_dir).paths():
        _damage(p)
    cfg = toy_config()
    plan = plan_run(cfg, "cpu", ALIGN.ids)
    assert Trainer(plan, run_dir).resume(lambda _m: None) is None
    with pytest.raises(SalctlError, match="has no readable checkpoint"):
        _policy("r1", run_dir, "latest", None, plan, lambda _m: None)
    with pytest.raises(SalctlError, match="no readable checkpoint to probe"):
        load_actor(run_dir, cfg, ALIGN.ids, lambda _m: None)


def test_an_intact_checkpoint_that_cannot_be_loaded_stops_every_reader(trained, tmp_path, monkeypatch):
    import torch

    from salctl.render.films import _policy

    run_dir = _copy(trained, tmp_path / "run")
    plan = plan_run(toy_config(), "cpu", ALIGN.ids)

    def refuse(*a, **k):
        raise MemoryError("no room")

    monkeypatch.setattr(torch, "load", refuse)
    for read in (lambda: Trainer(plan, run_dir).resume(),
                 lambda: _policy("r1", run_dir, "latest", None, plan, None)):
        with pytest.raises(SalctlError, match=r"checkpoint-0003\.pt is intact but could not be loaded"):
            read()
