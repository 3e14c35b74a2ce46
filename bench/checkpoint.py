"""Checkpoint cost as the replay buffers fill and wrap: incremental chunk files (salctl's
`Trainer.save_checkpoint`, `salctl.checkpoints`) beside the full-state checkpoint it replaced
(every buffer inside ``checkpoint-EEEE.pt``), on the same data in one run on this machine.

    .venv/bin/python bench/checkpoint.py [--capacity 100000] [--steps-per-epoch 5000]
                                         [--epochs 30] [--dir /tmp]

The run is the paper preset's (docs/protocol.md: MT10 and the ten kitchen tasks, 39-d and 62-d
observations, the paper's networks) with ``--capacity`` transitions per task and
``--steps-per-epoch`` vector steps between checkpoints; the transitions are random (no
simulator runs), added through `ReplayBuffer.add` as the loop adds them. After every epoch
both checkpoints are written (temp file, fsync, rename, the newest two kept), each into a run
directory of its own; the table gives, per epoch, the seconds and bytes each wrote and its run
directory's bytes. Then: the extra resident memory of one checkpoint of the full buffers, the
seconds to resume each (files just written, so mostly from the page cache), and the figures
scaled to the paper's 1e6 transitions per task (extrapolated from the measured throughput).
The defaults (20 tasks x 100k, 5,000 steps per epoch: the paper's 5% of capacity per epoch)
fit a 2-core, 24 GiB machine: about 0.9 GB of buffers, 3 GB of disk at most.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from salctl.buffers import FIELDS
from salctl.checkpoints import disk_rows_bound
from salctl.plan import plan_run
from salctl.presets import PRESETS, make_config
from salctl.training import CHECKPOINT_KEEP, Trainer, checkpoints

MB = 1e6


def dir_files(path: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``path``: relative name -> (bytes, mtime_ns)."""
    out = {}
    for root, _, files in os.walk(path):
        for f in files:
            st = os.stat(os.path.join(root, f))
            out[os.path.relpath(os.path.join(root, f), path)] = (st.st_size, st.st_mtime_ns)
    return out


def dir_bytes(path: Path) -> int:
    return sum(size for size, _ in dir_files(path).values())


def written(before: dict, after: dict) -> int:
    """Bytes of the files a checkpoint created or rewrote."""
    return sum(v[0] for k, v in after.items() if before.get(k) != v)


def old_save_checkpoint(trainer: Trainer, run_dir: Path) -> Path:
    """The checkpoint as it was before chunk files: format 1, copies of every buffer inside."""
    state = {
        "format": 1,
        "config": trainer.cfg.to_dict(),
        "epoch": trainer.epoch,
        "env_steps": trainer.env_steps,
        "learner": trainer.learner.state_dict(),
        "buffers": {d: b.state_dict() for d, b in trainer.buffers.items()},
        "rng": trainer._rng.bit_generator.state,
    }
    path = run_dir / f"checkpoint-{trainer.epoch:04d}.pt"
    tmp = path.with_suffix(".pt.tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    for old in checkpoints(run_dir)[:-CHECKPOINT_KEEP]:
        old.unlink(missing_ok=True)
    return path


def fill(trainer: Trainer, pools: dict, steps: int, start: int) -> None:
    for k in range(start, start + steps):
        for d, pool in pools.items():
            i = k % len(pool["reward"])
            trainer.buffers[d].add(pool["obs"][i], pool["action"][i], pool["reward"][i],
                                   pool["next_obs"][i], pool["terminated"][i])
    trainer.env_steps = start + steps


def peak_extra_rss(fn) -> float | None:
    """Resident bytes above the level before ``fn()`` at its peak (Linux), else None."""
    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets the peak (VmHWM) to now
    except OSError:
        return None

    def status(key: str) -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key):
                return int(line.split()[1]) * 1024
        raise KeyError(key)

    base = status("VmRSS:")
    fn()
    return float(status("VmHWM:") - base)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--capacity", type=int, default=100_000, help="transitions per task")
    ap.add_argument("--steps-per-epoch", type=int, default=5000)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--dir", default=None, help="where the two run directories go (a temp dir)")
    args = ap.parse_args()
    torch.set_num_threads(1)

    base = make_config(PRESETS["paper"])
    cfg = dataclasses.replace(base, train=dataclasses.replace(
        base.train, buffer_capacity=args.capacity, steps_per_epoch=args.steps_per_epoch,
        epochs=args.epochs))
    plan = plan_run(cfg, "cpu")
    root = Path(tempfile.mkdtemp(prefix="salctl-ckpt-bench-", dir=args.dir))
    new_dir, old_dir = root / "incremental", root / "full-state"
    old_dir.mkdir()
    trainer = Trainer(plan, new_dir)
    rng = np.random.default_rng(0)
    pools = {
        s.name: {
            "obs": rng.normal(size=(997, s.n_tasks, s.obs_dim)).astype(np.float32),
            "action": rng.uniform(-1, 1, (997, s.n_tasks, s.action_dim)).astype(np.float32),
            "reward": rng.normal(size=(997, s.n_tasks)).astype(np.float32),
            "next_obs": rng.normal(size=(997, s.n_tasks, s.obs_dim)).astype(np.float32),
            "terminated": (rng.random((997, s.n_tasks)) < 0.01).astype(np.float32),
        }
        for s in plan.domains
    }
    # Bytes of one vector step of every task (all five stored fields).
    per_step = sum(getattr(b, f)[:, 0].nbytes for b in trainer.buffers.values() for f in FIELDS)
    full_bytes = per_step * args.capacity
    shapes = ", ".join(f"{s.name} {s.n_tasks} x {s.obs_dim}-d" for s in plan.domains)
    print(f"{len(plan.task_keys)} tasks ({shapes}), "
          f"{args.capacity:,} transitions per task: {full_bytes / MB:,.0f} MB of replay when full; "
          f"{args.steps_per_epoch:,} steps per epoch "
          f"({per_step * args.steps_per_epoch / MB:,.1f} MB of new transitions); "
          f"run directories in {root}")
    print("stored: transitions per task; dir: the run directory; chunks/replay: its replay/ "
          "folder against the buffers' bytes")
    print(f"{'epoch':>5} {'stored':>8} | {'incremental: s':>14} {'MB written':>10} {'dir MB':>8} "
          f"{'chunks/replay':>13} | {'full-state: s':>13} {'MB written':>10} {'dir MB':>8}")
    rows = []
    for epoch in range(1, args.epochs + 1):
        fill(trainer, pools, args.steps_per_epoch, trainer.env_steps)
        trainer.epoch = epoch
        row = {"epoch": epoch, "stored": int(trainer.buffers["mw"].sizes()[0])}
        for name, save, where in (
            ("new", trainer.save_checkpoint, new_dir),
            ("old", lambda: old_save_checkpoint(trainer, old_dir), old_dir),
        ):
            before = dir_files(where)
            t0 = time.perf_counter()
            save()
            row[f"{name}_s"] = time.perf_counter() - t0
            after = dir_files(where)
            row[f"{name}_written"] = written(before, after)
            row[f"{name}_dir"] = sum(v[0] for v in after.values())
            row[f"{name}_chunks"] = sum(v[0] for k, v in after.items() if k.startswith("replay"))
        replay = per_step * row["stored"]
        rows.append(row)
        print(f"{epoch:>5} {row['stored']:>8,} | {row['new_s']:>14.2f} "
              f"{row['new_written'] / MB:>10.1f} {row['new_dir'] / MB:>8.0f} "
              f"{row['new_chunks'] / replay:>13.3f} | {row['old_s']:>13.2f} "
              f"{row['old_written'] / MB:>10.1f} {row['old_dir'] / MB:>8.0f}", flush=True)

    full = [r for r in rows if r["stored"] >= args.capacity]
    wrapped = full[1:] or full
    if wrapped:
        mean = lambda k: float(np.mean([r[k] for r in wrapped]))  # noqa: E731
        print(f"\nonce full ({len(wrapped)} epochs): incremental {mean('new_s'):.2f} s and "
              f"{mean('new_written') / MB:.1f} MB per checkpoint, run directory "
              f"{max(r['new_dir'] for r in wrapped) / full_bytes:.3f}x the replay bytes at most "
              f"(its chunk files {max(r['new_chunks'] for r in wrapped) / full_bytes:.3f}x); "
              f"full-state {mean('old_s'):.2f} s and {mean('old_written') / MB:.0f} MB per "
              f"checkpoint, run directory {max(r['old_dir'] for r in wrapped) / full_bytes:.2f}x")
        spread = [r["new_written"] for r in rows[1:]]
        print(f"incremental bytes per checkpoint after the first: {min(spread) / MB:.1f} .. "
              f"{max(spread) / MB:.1f} MB (flat while filling and wrapping)")

    # One more epoch, then one checkpoint of each with its resident-memory peak.
    fill(trainer, pools, args.steps_per_epoch, trainer.env_steps)
    trainer.epoch = args.epochs + 1
    extra_new = peak_extra_rss(trainer.save_checkpoint)
    extra_old = peak_extra_rss(lambda: old_save_checkpoint(trainer, old_dir))
    if extra_new is not None:
        print(f"extra resident memory during one checkpoint (buffers {full_bytes / MB:,.0f} MB): "
              f"incremental {extra_new / MB:,.0f} MB, full-state {extra_old / MB:,.0f} MB")
    for name, where in (("incremental", new_dir), ("full-state", old_dir)):
        t0 = time.perf_counter()
        other = Trainer(plan, where)
        got = other.resume()
        dt = time.perf_counter() - t0
        assert got is not None and other.epoch == trainer.epoch
        for d, b in trainer.buffers.items():
            assert np.array_equal(b.obs, other.buffers[d].obs), (name, d)
        print(f"resume {name}: {dt:.2f} s ({dir_bytes(where) / MB:,.0f} MB on disk), "
              "buffers equal to the ones in memory")
        del other

    if wrapped:
        mbps_new = np.mean([r["new_written"] / r["new_s"] for r in wrapped]) / MB
        mbps_old = np.mean([r["old_written"] / r["old_s"] for r in wrapped]) / MB
        # torch.save pickles numpy arrays with protocol 2, which stores their bytes as latin-1
        # text: the full-state file is about 1.5x the replay bytes (measured here, not assumed).
        small = checkpoints(new_dir)[-1].stat().st_size  # the state besides the buffers
        inflate = (float(np.mean([r["old_written"] for r in wrapped])) - small) / full_bytes
        paper_full = per_step * 1_000_000
        print(f"\nfull-state checkpoints wrote {inflate:.2f}x the replay bytes. Extrapolated to "
              f"1e6 transitions per task ({paper_full / 1e9:.2f} GB of replay) at this run's "
              f"write rates (incremental {mbps_new:.0f} MB/s, full-state {mbps_old:.0f} MB/s), "
              "the small state left out:")
        for preset, spe in (("paper", 50_000), ("paper-proto", 10_000)):
            chunk = per_step * spe
            bound = per_step * disk_rows_bound(1_000_000, spe)
            old = inflate * paper_full
            print(f"  {preset} ({spe:,} steps per epoch): incremental {chunk / 1e9:.2f} GB, "
                  f"~{chunk / MB / mbps_new:.1f} s per checkpoint, chunk files <= "
                  f"{bound / 1e9:.2f} GB ({bound / paper_full:.2f}x); full-state "
                  f"{old / 1e9:.1f} GB, ~{old / MB / mbps_old:.0f} s per checkpoint, "
                  f"{2 * old / 1e9:.0f} GB kept, {3 * old / 1e9:.0f} GB while writing")
    shutil.rmtree(root)


if __name__ == "__main__":
    main()
