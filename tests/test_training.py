"""The training loop on a fake domain (fast) and on the real ones (one mini run)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import toy_domain

from salctl.alignments import Alignment
from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
from salctl.envs.registry import DOMAINS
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


def run(cfg, tmp_path, name, **kw):
    trainer = Trainer(plan_run(cfg, "cpu", ALIGN.ids), tmp_path / name)
    trainer.resume()
    records, artifacts = [], []
    trainer.run(on_epoch=records.append, on_artifact=lambda *a: artifacts.append(a), **kw)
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
