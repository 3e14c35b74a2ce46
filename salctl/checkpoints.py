"""A run directory's checkpoints: `CheckpointManager` writes, prunes and reads them with one
fallback policy (resuming, rendering and inference all read through it), and the replay
buffers' incremental chunk files with checksums.

A checkpoint ``checkpoint-EEEE.pt`` (`CheckpointManager.write` of
`salctl.training.Trainer.state_dict`) holds the small
state: networks, optimisers, generators, counters, each buffer's positions, sizes and add
counters (`salctl.buffers.ReplayBuffer.state_dict` without its storage) and the manifest of the
chunk files below. The transitions are under ``replay/`` in the run directory: each checkpoint
writes, per domain, one chunk holding the transitions added since the previous checkpoint, so a
checkpoint writes one epoch of transitions however full the buffers are, and never copies a
buffer in memory (rows go from the buffer's arrays to the file as they lie).

Chunk file ``replay/<domain>-<seq>.chunk`` (``seq``: six or more digits, one per checkpoint
write, above every ``seq`` the directory and the manifest in memory hold):

* the line ``SALCTL-REPLAY-CHUNK 1``;
* a JSON header on one line: ``domain``, ``seq``, ``n_tasks``, ``capacity``, ``fields`` (name,
  numpy dtype string, row shape, in `salctl.buffers.FIELDS` order) and per task ``start`` and
  ``stop``, padded with spaces so that the data starts at a multiple of 64 bytes;
* the raw arrays: for each field, for each task, the rows of adds ``start .. stop - 1`` of that
  task in add order (at most ``capacity`` of them).

Adds are counted per task (`salctl.buffers.ReplayBuffer.added`): add ``k`` lives in slot
``k % capacity`` until add ``k + capacity`` overwrites it. The manifest lists, per domain and
oldest first, each chunk's file name, ``seq``, ``start``, ``stop``, byte length and the SHA-256
of the whole file.

Restore replays a checkpoint's chunks in order onto fresh zeroed storage (a later write of a
slot overwrites an earlier one) after checking that they cover every stored transition; each
file's length, header and checksum are checked as it is read. A missing, short or altered chunk
refuses the checkpoint (`ChunkError`), and the caller falls back to the previous checkpoint.

Pruning: a chunk leaves the manifest once every row it holds has been overwritten (for every
task, ``stop <= added - size``: none of its adds is among the last ``size`` of that task). A
file is deleted once no kept checkpoint lists it, so the previous checkpoint's chunks stay for
as long as it is kept to fall back on. The run directory then holds, per task, about
``capacity + 2 * steps_per_epoch`` rows (`disk_rows_bound`), one epoch more for the moment
between writing a chunk and pruning.

A second copy: with two copies (``ChunkStore(copies=2)``: a run's recorded replay copies,
`salctl.settings.Settings.replay_copies`, ``$SALCTL_REPLAY_COPIES=2`` when the run was
created) every chunk is also written under
``replay-copy/`` (twice the replay's disk), and a chunk that fails its checks is read from its
copy. The two kept checkpoints share all but their newest chunks, so only a copy lets a run
survive a damaged shared chunk; with one copy (the default) such a run has no readable
checkpoint, and its resume is refused until ``--restart``.

Write order, safe against a kill at any point: each chunk to a temp file, fsync, rename, fsync
of ``replay/``; then the checkpoint (temp file, fsync, rename); only then are old checkpoints
deleted, then the chunk files no kept checkpoint lists and any temp file a killed write left.
A chunk written but not yet listed by a renamed checkpoint is an orphan the next write deletes.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from salctl.buffers import FIELDS, ReplayBuffer, lazy_zeros
from salctl.errors import SalctlError

log = logging.getLogger(__name__)

__all__ = [
    "CHECKPOINT_KEEP", "CHUNK_DIR", "COPY_DIR", "CheckpointManager", "ChunkError", "ChunkStore",
    "Damaged", "check_digest", "checkpoints", "digest_path", "disk_rows_bound", "fsync_dir",
    "read_checkpoint", "read_manifest", "write_digest",
]

CHUNK_DIR = "replay"
"""The run directory's folder of chunk files."""
COPY_DIR = "replay-copy"
"""Where the second copy of each chunk goes, with two copies."""

MAGIC = b"SALCTL-REPLAY-CHUNK 1\n"
MANIFEST_VERSION = 1
_ALIGN = 64
_SKIP_PIECE = 1 << 24
_CHUNK = re.compile(r"^(?P<domain>.+)-(?P<seq>\d{6,})\.chunk$")
_DOMAIN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_TEMP = re.compile(r"^\.(?P<name>.+-\d{6,}\.chunk)\.tmp$")


class ChunkError(SalctlError):
    """A replay chunk a checkpoint lists is missing, cut short, altered, or does not fit it."""


def disk_rows_bound(capacity: int, steps_per_epoch: int) -> int:
    """Rows per task the chunk files of the two kept checkpoints hold at most, between
    checkpoints: the newest checkpoint's stored transitions plus up to two epochs' worth of
    overwritten ones in the chunks that straddle the ring's oldest slot."""
    return capacity + 2 * min(steps_per_epoch, capacity)


def fsync_dir(path: Path) -> None:
    """Make the renames in directory ``path`` durable (POSIX; elsewhere a no-op)."""
    if os.name != "posix":
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _segments(start: int, stop: int, capacity: int) -> list[tuple[int, int]]:
    """Slot ranges of adds ``start .. stop - 1`` (at most ``capacity`` of them), in add order."""
    n = stop - start
    if n <= 0:
        return []
    s = start % capacity
    first = min(n, capacity - s)
    return [(s, s + first)] if first == n else [(s, capacity), (0, n - first)]


def _bytes(a: np.ndarray) -> memoryview:
    """``a``'s bytes without a copy (``a`` is a contiguous slice of one task's ring)."""
    return memoryview(a).cast("B")


def _fields(storage: Mapping[str, np.ndarray]) -> list:
    return [[f, storage[f].dtype.str, list(storage[f].shape[2:])] for f in FIELDS]


def _header(domain: str, seq: int, buf: ReplayBuffer, start: list[int], stop: list[int]) -> dict:
    return {
        "domain": domain, "seq": seq, "n_tasks": buf.n_tasks, "capacity": buf.capacity,
        "fields": _fields({f: getattr(buf, f) for f in FIELDS}), "start": start, "stop": stop,
    }


def _encode_header(header: dict) -> bytes:
    text = json.dumps(header, separators=(",", ":")).encode()
    pad = -(len(MAGIC) + len(text) + 1) % _ALIGN
    return MAGIC + text + b" " * pad + b"\n"


def write_chunk(path: Path, domain: str, seq: int, buf: ReplayBuffer,
                start: list[int], stop: list[int]) -> dict:
    """Write adds ``start[i] .. stop[i] - 1`` of every task ``i`` of ``buf`` to ``path``
    (temp file, fsync, rename); returns the chunk's manifest record."""
    tmp = path.with_name(f".{path.name}.tmp")
    digest = hashlib.sha256()
    size = 0
    with open(tmp, "wb") as f:

        def put(data) -> None:
            nonlocal size
            digest.update(data)
            f.write(data)
            size += len(data)

        put(_encode_header(_header(domain, seq, buf, start, stop)))
        for name in FIELDS:
            arr = getattr(buf, name)
            for t in range(buf.n_tasks):
                for a, b in _segments(start[t], stop[t], buf.capacity):
                    put(_bytes(arr[t, a:b]))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return {"file": path.name, "seq": seq, "start": list(start), "stop": list(stop),
            "bytes": size, "sha256": digest.hexdigest()}


def _read_exactly(f, view: memoryview, what: str) -> None:
    got = 0
    while got < len(view):
        n = f.readinto(view[got:])
        if not n:
            raise ChunkError(f"{what} is cut short")
        got += n


def read_chunk(path: Path, record: dict, domain: str, storage: Mapping[str, np.ndarray]) -> None:
    """Replay the chunk ``record`` names onto ``storage`` (field -> ``[n_tasks, capacity, ...]``)
    after checking its length and header; its checksum is checked at the end, so a refused
    chunk may have written into ``storage`` (fresh storage, discarded on refusal)."""
    what = f"replay chunk {CHUNK_DIR}/{record['file']}"
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ChunkError(f"{what} is missing") from None
    if size != record["bytes"]:
        state = "cut short" if size < record["bytes"] else "longer than recorded"
        raise ChunkError(f"{what} is {state}, {size} of {record['bytes']} bytes")
    n_tasks, capacity = storage[FIELDS[0]].shape[:2]
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise ChunkError(f"{what} is not a salctl replay chunk: altered or corrupt")
        line = f.readline(1 << 20)
        digest.update(magic)
        digest.update(line)
        try:
            header = json.loads(line)
        except ValueError:
            raise ChunkError(f"{what} has an unreadable header: altered or corrupt") from None
        want = {"domain": domain, "seq": record["seq"], "n_tasks": n_tasks, "capacity": capacity,
                "fields": _fields(storage), "start": record["start"], "stop": record["stop"]}
        if header != want:
            bad = next((k for k in want if header.get(k) != want[k]), "header")
            raise ChunkError(f"{what} does not match its checkpoint: its {bad} differs")
        for name in FIELDS:
            arr = storage[name]
            for t in range(n_tasks):
                for a, b in _segments(record["start"][t], record["stop"][t], capacity):
                    view = _bytes(arr[t, a:b])
                    _read_exactly(f, view, what)
                    digest.update(view)
    if digest.hexdigest() != record["sha256"]:
        raise ChunkError(f"{what} fails its SHA-256 check: altered or corrupt")


def _check_cover(domain: str, records: list[dict], state: dict) -> None:
    """The chunks must hold every stored transition (the last ``size`` adds of each task), in
    increasing add order, and nothing past the state's add counters."""
    added = np.asarray(state["added"], np.int64)
    live = added - np.asarray(state["size"], np.int64)
    capacity = int(state["capacity"])
    for t in range(added.shape[0]):
        cur, prev = int(live[t]), None
        for r in records:
            s, e = int(r["start"][t]), int(r["stop"][t])
            if s >= e:
                continue
            if e - s > capacity or e > added[t] or (prev is not None and s < prev):
                raise ChunkError(f"replay manifest of {domain} is inconsistent at task {t}")
            if s > cur:
                raise ChunkError(
                    f"replay manifest of {domain} misses adds {cur}..{s - 1} of task {t}")
            cur, prev = max(cur, e), e
        if cur != added[t]:
            raise ChunkError(
                f"replay manifest of {domain} ends at add {cur} of task {t}, its buffer at "
                f"{int(added[t])}")


class ChunkStore:
    """A run directory's replay chunk files, and the manifest of the buffers in memory.
    ``copies``: chunk files written per chunk, 1 or 2 (the second under `COPY_DIR`)."""

    def __init__(self, run_dir: Path, copies: int = 1):
        if copies not in (1, 2):
            raise SalctlError(f"replay copies is {copies!r}; it takes 1 or 2")
        self.copies = copies
        self.dir = Path(run_dir) / CHUNK_DIR
        self.copy_dir = Path(run_dir) / COPY_DIR
        self.chunks: dict[str, list[dict]] = {}
        """Domain -> its chunk records, oldest first: what the buffers in memory are made of."""
        self._listed: dict[str, dict] = {}
        """Checkpoint file name -> its manifest, for those written or loaded by this store."""

    def manifest(self) -> dict:
        """The chunk manifest a checkpoint of the buffers in memory records (a copy)."""
        return {"version": MANIFEST_VERSION, "checksum": "sha256",
                "domains": copy.deepcopy(self.chunks)}

    def adopt(self, manifest: dict | None, checkpoint: str | None = None) -> None:
        """The buffers were restored from ``manifest`` (None: from a checkpoint without chunk
        files, whose stored transitions the next `write` writes whole)."""
        self.chunks = copy.deepcopy(manifest["domains"]) if manifest else {}
        if checkpoint is not None and manifest is not None:
            self._listed[checkpoint] = copy.deepcopy(manifest)

    def remember(self, checkpoint: str, manifest: dict) -> None:
        """Checkpoint file ``checkpoint`` was written with ``manifest``."""
        self._listed[checkpoint] = copy.deepcopy(manifest)

    def write(self, buffers: Mapping[str, ReplayBuffer]) -> list[dict]:
        """Write, per domain, the transitions added since the last chunk as one chunk file, and
        drop the chunks all of whose rows are overwritten from the manifest (their files stay
        until `collect`). Returns the new chunks' records."""
        self.dir.mkdir(parents=True, exist_ok=True)
        copies = self.copies
        if copies == 2:
            self.copy_dir.mkdir(exist_ok=True)
        seq = self._next_seq()
        new = []
        for d, buf in buffers.items():
            if not _DOMAIN.fullmatch(d):
                raise SalctlError(f"domain name {d!r} cannot name a replay chunk file")
            chunks = self.chunks.setdefault(d, [])
            added, size = buf.added(), buf.sizes()
            live = added - size
            done = np.asarray(chunks[-1]["stop"], np.int64) if chunks else live
            if (done > added).any():
                raise SalctlError(
                    f"replay chunks of {d} run past its buffer (adds {done.tolist()} against "
                    f"{added.tolist()}): a buffer was restored without its chunk manifest")
            start = np.maximum(done, live)
            if (start < added).any():
                path = self.dir / f"{d}-{seq:06d}.chunk"
                rec = write_chunk(path, d, seq, buf, start.tolist(), added.tolist())
                if copies == 2:
                    write_chunk(self.copy_dir / path.name, d, seq, buf, start.tolist(), added.tolist())
                chunks.append(rec)
                new.append(rec)
            self.chunks[d] = [
                r for r in chunks
                if (np.maximum(np.asarray(r["start"]), live) < np.asarray(r["stop"])).any()
            ]
        if new:
            fsync_dir(self.dir)
            if copies == 2:
                fsync_dir(self.copy_dir)
        return new

    def restore(self, domain: str, buf: ReplayBuffer, state: dict,
                manifest: dict) -> dict[str, np.ndarray]:
        """Fresh storage for ``buf`` rebuilt from ``manifest``'s chunks of ``domain``, for the
        buffer state ``state`` (`ReplayBuffer.state_dict` without storage). Raises `ChunkError`
        when a chunk is missing, cut short or altered, or the chunks do not fit ``state``."""
        if manifest.get("version") != MANIFEST_VERSION:
            raise ChunkError(f"replay manifest version {manifest.get('version')} is unknown")
        records = manifest["domains"].get(domain, [])
        _check_cover(domain, records, state)
        # np.zeros maps pages lazily, as a fresh buffer's do: unfilled slots cost no memory.
        # (np.zeros_like writes every page: an 800 MB array took the process to 790 MB.)
        storage = {f: lazy_zeros(getattr(buf, f)) for f in FIELDS}
        for r in records:
            try:
                read_chunk(self.dir / r["file"], r, domain, storage)
            except ChunkError as e:
                copy_path = self.copy_dir / r["file"]
                if not copy_path.exists():
                    raise
                # The copy rewrites every row the damaged file may have half-written.
                read_chunk(copy_path, r, domain, storage)
                log.warning("%s; read its copy in %s/ instead", e, COPY_DIR)
        return storage

    def collect(self, kept: Iterable[Path]) -> int:
        """Delete the chunk files no checkpoint in ``kept`` lists, and temp files of killed
        writes; returns the bytes freed. A kept checkpoint neither written nor loaded here is
        read from disk for its manifest."""
        kept = list(kept)
        self._listed = {p.name: self._listed[p.name] for p in kept if p.name in self._listed}
        wanted = set()
        for p in kept:
            manifest = self._listed.get(p.name) or read_manifest(p)
            for records in (manifest or {}).get("domains", {}).values():
                wanted.update(r["file"] for r in records)
        freed = 0
        for folder in (self.dir, self.copy_dir):
            if not folder.is_dir():
                continue
            for entry in folder.iterdir():
                name = entry.name
                if (_CHUNK.match(name) and name not in wanted) or _TEMP.match(name):
                    freed += entry.stat().st_size
                    entry.unlink(missing_ok=True)
        return freed

    def _next_seq(self) -> int:
        seqs = [int(r["seq"]) for rs in self.chunks.values() for r in rs]
        if self.dir.is_dir():
            for entry in self.dir.iterdir():
                temp = _TEMP.match(entry.name)
                m = _CHUNK.match(temp["name"] if temp else entry.name)
                if m:
                    seqs.append(int(m["seq"]))
        return max(seqs, default=0) + 1


# ---- checkpoint files ---------------------------------------------------------------------------


def checkpoints(run_dir: Path) -> list[Path]:
    """Checkpoints of ``run_dir``, oldest first."""
    return sorted(Path(run_dir).glob("checkpoint-*.pt"))


def digest_path(checkpoint: Path) -> Path:
    """Where a checkpoint's length and checksum are kept: ``checkpoint-EEEE.sha256``."""
    return checkpoint.with_suffix(".sha256")


def write_digest(data: Path, out: Path) -> None:
    """``out`` holds ``data``'s byte length and sha256, written atomically and fsynced."""
    digest = hashlib.sha256()
    with open(data, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    tmp = out.with_suffix(".sha256.tmp")
    with open(tmp, "w") as f:
        f.write(f"{data.stat().st_size} {digest.hexdigest()}\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, out)


def check_digest(data: Path, digest: Path) -> str | None:
    """What is wrong with ``data`` against its recorded length and checksum (None: intact, or
    no record: a checkpoint of an older salctl)."""
    try:
        size, want = digest.read_text().split()
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return f"its checksum file {digest.name} is unreadable"
    have = data.stat().st_size
    if have != int(size):
        return f"cut short or grown: {have} of {size} bytes"
    h = hashlib.sha256()
    with open(data, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return None if h.hexdigest() == want else "altered: its checksum differs"


# ---- the checkpoint manager ---------------------------------------------------------------------

CHECKPOINT_KEEP = 2
"""Checkpoints kept in a run directory: the newest, and one to fall back on if it is cut short."""


class Damaged(SalctlError):
    """A checkpoint file is cut short or altered: its length or checksum differs from its
    record, or (written without one) it fails to unpickle. A reader falls back past it."""


def _damaged(e: Exception) -> bool:
    """Whether ``torch.load``'s error says the file itself is damaged (for checkpoints written
    before they had checksums): an unpickling or archive error."""
    import pickle
    import zipfile

    if isinstance(e, pickle.UnpicklingError | EOFError | zipfile.BadZipFile):
        return True
    text = str(e)
    return isinstance(e, RuntimeError) and any(
        k in text for k in ("PytorchStreamReader", "zip archive", "invalid load key", "unexpected EOF")
    )


def read_checkpoint(path: Path, device: str = "cpu") -> dict:
    """The state in checkpoint file ``path``, checked against its recorded length and checksum.
    Raises `Damaged` when it is cut short or altered, and one `SalctlError` line when it is
    intact but cannot be loaded (out of memory, a library that cannot read it): a reader must
    not fall back past that, or it would throw the checkpoint's epochs away."""
    import torch

    damage = check_digest(path, digest_path(path))
    if damage is not None:
        raise Damaged(damage)
    try:
        return torch.load(path, map_location=device, weights_only=False)
    except Exception as e:
        if digest_path(path).exists() or not _damaged(e):
            raise SalctlError(
                f"checkpoint {path.name} is intact but could not be loaded "
                f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                "nothing was changed: mend the cause and try again"
            ) from None
        raise Damaged(type(e).__name__) from None


def read_manifest(checkpoint: Path) -> dict | None:
    """The chunk manifest of a checkpoint file on disk; None when it is damaged, unreadable or
    predates chunk files (`read_checkpoint`'s checks)."""
    try:
        state = read_checkpoint(checkpoint)
    except SalctlError:  # it lists nothing that must be kept
        return None
    return state.get("replay") if isinstance(state, dict) else None


class CheckpointManager:
    """The checkpoints of run directory ``run_dir`` (``checkpoint-EEEE.pt``, each with its
    ``.sha256`` record and the replay chunks it lists): `write` and prune them, and read them
    with one fallback policy (`newest`), which resuming, rendering and inference all use.

    The policy: the newest checkpoint is used unless it is damaged (`Damaged`: cut short or
    altered) or a replay chunk it lists is (`ChunkError`, for a reader that restores the
    replay); then the one before it, said through ``notice``. An intact checkpoint that fails
    to load for another reason stops the reader in one line (`read_checkpoint`).

    ``copies``: the replay chunk files `write` writes per chunk (`ChunkStore`; the run's
    recorded replay copies). A reader reads a chunk's copy when there is one, whatever it is."""

    def __init__(self, run_dir: Path, keep: int = CHECKPOINT_KEEP, copies: int = 1):
        self.run_dir = Path(run_dir)
        self.keep = keep
        self.store = ChunkStore(self.run_dir, copies=copies)
        """The run directory's replay chunk files (module docstring)."""

    def paths(self) -> list[Path]:
        """The checkpoint files, oldest first."""
        return checkpoints(self.run_dir)

    def epochs(self) -> dict[int, Path]:
        """Epoch -> its checkpoint file."""
        return {int(p.stem.rsplit("-", 1)[1]): p for p in self.paths()}

    # ---- writing

    def write(self, epoch: int, buffers: Mapping[str, ReplayBuffer], state: Callable[[], dict]) -> Path:
        """Write the replay transitions added since the last checkpoint (one chunk file per
        domain), then ``checkpoint-EEEE.pt`` of ``state()`` (called once the chunks are
        written, so the manifest it holds lists them) atomically (temp file, fsync, rename);
        then prune: the newest `keep` checkpoints at or before this one stay, with the chunk
        files they list. A write the disk refuses (full, or past a file size limit) leaves the
        kept checkpoints as they were, deletes its own temp files and raises one line."""
        try:
            return self._write(epoch, buffers, state)
        except OSError as e:
            for tmp in [*self.run_dir.glob("checkpoint-*.tmp"),
                        *(self.run_dir / CHUNK_DIR).glob(".*.chunk.tmp"),
                        *(self.run_dir / COPY_DIR).glob(".*.chunk.tmp")]:
                tmp.unlink(missing_ok=True)
            kept = self.paths()
            raise SalctlError(
                f"checkpoint of epoch {epoch} not written ({e.strerror or e}); the run "
                f"resumes from {kept[-1].name if kept else 'its start'} once the disk has room"
            ) from None

    def _write(self, epoch: int, buffers: Mapping[str, ReplayBuffer], state_of) -> Path:
        import torch

        self.store.write(buffers)
        path = self.run_dir / f"checkpoint-{epoch:04d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        state = state_of()
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        # Its length and checksum, so a reader tells a damaged file from one it cannot load
        # for another reason. Written before the checkpoint appears under its name.
        write_digest(tmp, digest_path(path))
        os.replace(tmp, path)
        fsync_dir(self.run_dir)
        self.store.remember(path.name, state["replay"])
        self.prune(path)
        return path

    def prune(self, newest: Path) -> None:
        """Keep ``newest`` and the `keep` - 1 checkpoints before it; delete the others (a newer
        one is one a resume fell back past: unusable), their records, stale temp files, and
        the chunk files no kept checkpoint lists."""
        older = [p for p in self.paths() if p.name < newest.name]
        n_older = self.keep - 1
        kept = [*(older[-n_older:] if n_older else []), newest]
        for old in self.paths():
            if old not in kept:
                old.unlink(missing_ok=True)
                digest_path(old).unlink(missing_ok=True)
        for stale in [*self.run_dir.glob("checkpoint-*.pt.tmp"),
                      *self.run_dir.glob("checkpoint-*.sha256.tmp")]:
            stale.unlink(missing_ok=True)
        self.store.collect(kept)

    # ---- reading

    def read(self, epoch: int, device: str = "cpu") -> dict:
        """The state of the checkpoint of ``epoch`` (`read_checkpoint`: `Damaged` when it is
        damaged, no fallback: that epoch was asked for)."""
        return read_checkpoint(self.epochs()[epoch], device)

    def newest(self, use: Callable[[Path, dict], Any] | None = None, device: str = "cpu",
               notice: Callable[[str], None] | None = None) -> tuple[Path, Any] | None:
        """The newest usable checkpoint and ``use(path, state)`` (default the state), by the
        class's fallback policy: a damaged checkpoint, or one whose ``use`` raises `ChunkError`,
        is passed over for the one before it, said through ``notice`` (else the log). An intact
        checkpoint that ``use`` finds of another learner (a plain `ValueError`, as
        `torch.nn.Module.load_state_dict` raises) stops the search with one line. None when no
        checkpoint is usable (or there is none)."""
        notice = notice or log.warning
        for path in reversed(self.paths()):
            try:
                state = read_checkpoint(path, device)
                value = state if use is None else use(path, state)
            except (Damaged, ChunkError) as e:
                notice(f"checkpoint {path.name} is unreadable ({e}); falling back to the previous one")
                continue
            except SalctlError:
                raise
            except ValueError as e:  # intact, but of another learner
                raise SalctlError(f"checkpoint {path.name} does not fit this run: {e}; nothing "
                                  "was changed") from None
            if isinstance(state, dict) and "replay" in state:
                self.store.remember(path.name, state["replay"])
            return path, value
        return None
