"""What a run writes beside its records when an epoch's evaluation is in: the epoch observers.

The training loop (`salctl.training.Trainer.run`) is given a list of observers and calls each,
in order, with the finished epoch (`EpochEnd`); each returns the files it wrote as
``(kind, path, meta)``, which the loop hands to its ``on_artifact`` callback (the database
lists them). The loop imports none of them: `run_observers` is what `salctl.launch` gives a
run, and a caller that wants none passes none.

- `LatentsWriter` (``latents``): the t-SNE latents of the evaluation's states (paper 4.6) at
  the capture epochs (the first and the last), ``latents-EEEE.npz``;
- `AffinityWriter` (``affinity``): the TAG sums (``train.affinity_every``),
  ``affinity-EEEE.npz``, which `salctl.infer.methods` reads;
- `VideoWriter` (``video``): a clip of each domain every ``train.video_every`` epochs and at
  the last (`salctl.render.film_epoch`), whose frames also go, once, to each of its clip sinks
  (the TensorBoard log's animated images).

An observer says, before the evaluation starts, whether it needs the evaluated policy
(`wants_policy`); the loop then keeps one CPU copy of it for all of them. Observers only read:
a run with or without them records the same epochs.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from salctl.records import EpochEnd

__all__ = ["AffinityWriter", "EpochEnd", "EpochObserver", "LatentsWriter", "VideoWriter",
           "films", "run_observers"]

Artifact = tuple[str, Path, dict]
"""``(kind, path, meta)`` of a file an observer wrote."""


class EpochObserver(Protocol):
    phase: str
    """Which of `salctl.training.PHASES` its time counts under."""

    def wants_policy(self, plan, epoch: int, keeps_states: bool) -> bool: ...

    def __call__(self, end: EpochEnd) -> Iterable[Artifact]: ...


def _save(run_dir: Path, name: str, save: Callable[[Path], None]) -> Path:
    """Write ``run_dir/name`` through a temp file renamed when complete."""
    path = Path(run_dir) / name
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    save(tmp)
    os.replace(tmp, path)
    return path


class LatentsWriter:
    """Latents of the evaluation states through the evaluated policy: one ``.npz`` per capture
    epoch with ``translation`` and ``trunk`` (each domain's trunk input and output, one width
    for every domain: the latent, or the padded input), ``task`` and ``domain`` per point."""

    phase = "latents"

    def wants_policy(self, plan, epoch: int, keeps_states: bool) -> bool:
        return keeps_states

    def __call__(self, end: EpochEnd) -> list[Artifact]:
        import torch

        if end.states is None or end.policy is None:
            return []
        specs = end.plan.domains
        tasks, domains, trans, trunk = [], [], [], []
        for s in specs:
            st = np.stack([end.states[k] for k in s.task_keys])
            n, k = st.shape[:2]
            idx = np.repeat(np.arange(n), k)
            obs_t = torch.as_tensor(st.reshape(n * k, -1), dtype=torch.float32)
            with torch.no_grad():
                _, xs, hs = end.policy.forward_with_latents([(s.name, obs_t, torch.as_tensor(idx))])
            tasks += [s.task_keys[j] for j in idx]
            domains += [s.name] * (n * k)
            trans.append(xs[0].numpy())
            trunk.append(hs[0].numpy())
        arrays = {"translation": np.concatenate(trans), "trunk": np.concatenate(trunk),
                  "task": np.array(tasks), "domain": np.array(domains)}
        path = _save(end.run_dir, f"latents-{end.epoch:04d}.npz",
                     lambda tmp: np.savez_compressed(tmp, **arrays))
        meta = {"points": len(tasks), "arch": end.plan.config.arch, "epoch": end.epoch}
        return [("latents", path, meta)]


class AffinityWriter:
    """The TAG sums up to the epoch as ``affinity-EEEE.npz``: ``tasks``, ``space``, ``sum`` and
    ``count`` (the whole run), ``epoch_sum`` and ``epoch_count`` (this epoch alone)."""

    phase = "latents"

    def wants_policy(self, plan, epoch: int, keeps_states: bool) -> bool:
        return False

    def __call__(self, end: EpochEnd) -> list[Artifact]:
        if end.affinity is None:
            return []
        acc = end.affinity
        space = end.plan.config.train.affinity_space
        path = _save(end.run_dir, f"affinity-{end.epoch:04d}.npz",
                     lambda tmp: np.savez(tmp, tasks=np.array(end.plan.task_keys),
                                          space=np.array(space), **acc))
        return [("affinity", path, {"measurements": int(acc["count"].max(initial=0)),
                                    "epoch": end.epoch})]


def films(train, epoch: int) -> bool:
    """Whether ``epoch`` is filmed: every ``train.video_every`` epochs, and the last."""
    return train.video_every > 0 and (epoch % train.video_every == 0 or epoch == train.epochs)


ClipSink = Callable[[int, str, Sequence[np.ndarray], float], None]
"""``(epoch, domain, frames, fps)``: a view that shows a clip (`salctl.tensorboard`)."""


class VideoWriter:
    """The clips of a filming epoch (`films`), written by `salctl.render.film_epoch`; the
    frames of each also go to every one of ``clips``."""

    phase = "video"

    def __init__(self, clips: Sequence[ClipSink] = ()):
        self.clips = list(clips)

    def wants_policy(self, plan, epoch: int, keeps_states: bool) -> bool:
        return films(plan.config.train, epoch)

    def __call__(self, end: EpochEnd) -> list[Artifact]:
        if end.policy is None or not films(end.plan.config.train, end.epoch):
            return []
        from salctl.render import film_epoch

        return [("video", path, meta) for path, meta in
                film_epoch(end.policy, end.plan.domains, end.plan.config, end.epoch, end.run_dir,
                           self.clips, end.eval_by_place)]


def run_observers(clips: Sequence[ClipSink] = ()) -> list[EpochObserver]:
    """A run's observers: latents, the TAG sums and the clips (each does nothing where its
    ``train`` field asks for nothing), in the order their files are listed."""
    return [LatentsWriter(), AffinityWriter(), VideoWriter(clips)]
