"""Task-ID alignments: which tasks of different domains share a task ID (paper sections 4.3-4.4).

An alignment file is YAML with an ``ids`` mapping from task keys to non-negative integers; tasks
that share an ID are aligned and see the same one-hot. A file lists every task of each domain it
names; the tasks of a registered domain it does not name at all (a third-party domain, say) get
IDs of their own, after the file's largest. The one-hot a run feeds its networks has one slot
per distinct ID among the run's tasks.

Shipped files live in the repository's top-level ``alignments/`` folder, installed as the data
package ``salctl._alignments`` and found with `importlib.resources`; they are named by their
stem (``unique``, ``manual``, ``random-0`` ... ``random-4``); any other value is read as a path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np
import yaml

from salctl import yamlio
from salctl.envs.registry import DOMAINS, all_task_keys
from salctl.errors import SalctlError

AUTO = "auto"
"""``--alignment auto``: the alignment is inferred from a calibration run with unique IDs
before the run trains (`salctl.infer.auto`); until then the run's recorded IDs are unique."""

ALIGNMENTS_DIR: Traversable = files("salctl._alignments")
"""The shipped alignment files (the repository's ``alignments/`` folder, in a wheel too)."""


@dataclass(frozen=True)
class Alignment:
    """A validated alignment: task key -> integer ID for every registered task."""

    name: str
    path: str
    ids: dict[str, int]
    description: str = ""

    def groups(self, tasks: Sequence[str] | None = None) -> dict[int, list[str]]:
        """ID -> the task keys that share it, in registry order, over ``tasks`` (None: every
        registered task, a plugin domain's included)."""
        out: dict[int, list[str]] = {}
        for k in all_task_keys() if tasks is None else tasks:
            out.setdefault(self.ids[k], []).append(k)
        return dict(sorted(out.items()))

    def one_hot_index(self, tasks: Sequence[str]) -> dict[str, int]:
        """Task -> one-hot slot for a run on ``tasks``: distinct IDs in increasing order."""
        distinct = sorted({self.ids[t] for t in tasks})
        slot = {v: i for i, v in enumerate(distinct)}
        return {t: slot[self.ids[t]] for t in tasks}


def shipped_names() -> list[str]:
    """Names of the shipped alignments."""
    return sorted(p.name[:-5] for p in ALIGNMENTS_DIR.iterdir() if p.name.endswith(".yaml"))


def resolve_path(name_or_path: str) -> Path | Traversable:
    """The file of a shipped alignment name, or ``name_or_path`` as a path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise SalctlError(f"{p}: alignment file not found")
        return p
    shipped = ALIGNMENTS_DIR / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    raise SalctlError(
        f"unknown alignment {name_or_path!r}; shipped: {', '.join(shipped_names())} (or give a path)"
    )


def parse_alignment(text: str, source: str, name: str) -> Alignment:
    """Validate alignment YAML ``text``; errors name ``source``, the key and the problem."""
    try:
        data = yamlio.safe_load(text, source)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise SalctlError(f"{source}: YAML syntax error{where}: {getattr(e, 'problem', e)}") from None
    if not isinstance(data, dict) or not isinstance(data.get("ids"), dict):
        raise SalctlError(f"{source}: expected a mapping with an 'ids' mapping of task key -> ID")
    # ``inferred``: the evidence `salctl alignment infer` keeps (method, run, matrix).
    unknown_top = set(data) - {"name", "description", "ids", "inferred"}
    if unknown_top:
        raise SalctlError(f"{source}: unknown top-level key {sorted(unknown_top)[0]!r}")
    ids: dict[str, int] = {}
    known = all_task_keys()
    for key, value in data["ids"].items():
        if key not in known:
            domain = str(key).split("/", 1)[0]
            if "/" in str(key) and domain not in DOMAINS:
                raise SalctlError(
                    f"{source}: task {key!r} is of domain {domain!r}, which is not installed "
                    f"(domains: {', '.join(DOMAINS)}; a plugin domain needs its package)")
            raise SalctlError(f"{source}: unknown task {key!r} (task keys look like mw/reach-v3)")
        if isinstance(value, bool) or not isinstance(value, int):
            raise SalctlError(f"{source}: {key}: ID {value!r} is not an integer")
        if value < 0:
            raise SalctlError(f"{source}: {key}: ID {value} is negative")
        ids[key] = value
    named = {k.split("/", 1)[0] for k in ids}
    missing = [k for d in DOMAINS.values() if d.name in named for k in d.task_keys()
               if k not in ids]
    if missing:
        raise SalctlError(f"{source}: missing task {missing[0]!r} ({len(missing)} missing in all; "
                          "a file gives an ID to every task of each domain it names, trained or not)")
    ids = _fill_unique(ids)
    return Alignment(
        name=str(data.get("name") or name),
        path=source,
        ids={k: ids[k] for k in all_task_keys()},
        description=str(data.get("description") or "").strip(),
    )


def _fill_unique(ids: dict[str, int]) -> dict[str, int]:
    """``ids`` with every registered task it lacks given an ID of its own, after its largest."""
    out = dict(ids)
    nxt = max(out.values(), default=-1) + 1
    for k in all_task_keys():
        if k not in out:
            out[k], nxt = nxt, nxt + 1
    return out


def load_alignment(name_or_path: str) -> Alignment:
    """A shipped alignment by name, or an alignment file by path."""
    path = resolve_path(name_or_path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise SalctlError(f"{path}: cannot read alignment file: {e}") from None
    return parse_alignment(text, str(path), path.name.rsplit(".", 1)[0])


def random_alignment(
    seed: int, first: str | None = None, second: str | None = None
) -> dict[str, int]:
    """A seeded random one-to-one pairing of ``first``'s and ``second``'s tasks (paper 4.3);
    by default the first two registered domains (Meta-World and the kitchen).

    Task ``i`` of ``first`` keeps ID ``i``; a seeded permutation of ``second``'s tasks takes the
    same IDs, so every task of one domain is aligned with exactly one task of the other. Only
    the two domains' tasks are returned (what the shipped ``random-*`` files hold, whatever
    plugins are installed); loading the file gives any other domain's tasks IDs of their own.
    """
    names = list(DOMAINS)
    first = names[0] if first is None else first
    second = names[1] if second is None else second
    a, b = DOMAINS[first], DOMAINS[second]
    if len(a.tasks) != len(b.tasks):
        raise SalctlError(f"a one-to-one pairing needs equal task counts ({first}, {second})")
    perm = np.random.default_rng(seed).permutation(len(b.tasks))
    ids = {f"{first}/{t}": i for i, t in enumerate(a.tasks)}
    ids.update({f"{second}/{b.tasks[j]}": i for i, j in enumerate(perm)})
    return {k: ids[k] for k in all_task_keys() if k in ids}


def dump_alignment(name: str, description: str, ids: dict[str, int]) -> str:
    """The YAML text of an alignment file."""
    body = yaml.safe_dump(
        {"name": name, "description": description, "ids": ids}, sort_keys=False, width=100
    )
    return body
