"""`salctl envs`: the tasks of every domain."""

from __future__ import annotations

import re

import typer

from salctl.cli._out import console, print_json


def envs(
    wide: bool = typer.Option(False, "--wide", help="Every column in full: sizes, reward function, success rule and how the task is proven solvable (folded to the terminal's width)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON list instead of a table."),
) -> None:
    """List every task of every domain, each domain's sizes and episode length above its
    tasks. A row per task: its key, its reward function, whether a solver proves it solvable
    (docs/domains.md) and its success rule without its parenthesised asides, which wraps in
    the width the terminal leaves it. --wide: every field in full, with the proofs; --json:
    everything."""
    from salctl.envs import describe_tasks

    rows = describe_tasks()
    if json_out:
        print_json(rows)
        return
    out = console()
    if wide:
        out.print(_wide_table(rows))
        return
    from rich.table import Table

    from salctl.envs.registry import DOMAINS

    out.print(f"{len(rows)} tasks (--wide: every field in full, with the proofs; --json: all)",
              highlight=False)
    cells = [[r["key"], _reward(r), solved(r["proof"]), shorten(r["success"])] for r in rows]
    # Whole task keys, rewards and marks, as wide in every domain; the success rule wraps in
    # what is left.
    widths = [max(len(col), *(len(c[i]) for c in cells)) for i, col in enumerate(HEADER[:3])]
    for name in dict.fromkeys(r["domain"] for r in rows):
        mine = [c for c, r in zip(cells, rows, strict=True) if r["domain"] == name]
        first = next(r for r in rows if r["domain"] == name)
        label = DOMAINS[name].label if name in DOMAINS else name
        table = Table(
            title=f"{name}: {label}, {first['obs_dim']} obs, {first['action_dim']} actions, "
                  f"{first['max_episode_steps']} steps per episode",
            title_justify="left", box=None, pad_edge=False, highlight=False,
        )
        for col, width in zip(HEADER[:3], widths, strict=True):
            table.add_column(col, no_wrap=True, min_width=width)
        table.add_column(HEADER[3], overflow="fold")
        for c in mine:
            table.add_row(*c)
        out.print(table)


HEADER = ("key", "reward", "solved", "success")
"""The columns of `salctl envs`; `--wide` adds the sizes per task and the proofs."""


def shorten(text: str) -> str:
    """A rule or reward without its parenthesised asides (the site names, the joint fractions,
    "Meta-World v2 reward"), which `salctl envs --wide` keeps."""
    while True:
        shorter = re.sub(r"\s*\([^()]*\)", "", text)
        if shorter == text:
            return " ".join(text.split())
        text = shorter


REWARD_WIDTH = 12
"""The condensed table's reward column at most, so that the solver's verdict and the success
rule keep their room at 80 columns (--wide and --json keep every reward whole)."""


def _reward(row: dict) -> str:
    """The reward function, "its own" where it is the task's own (Meta-World's); of a reward
    described as "kind: sentence" (a plugin's), the kind, cut with "…" past `REWARD_WIDTH`."""
    reward = shorten(row["reward"])
    if reward == row["task"]:
        return "its own"
    reward = reward.split(":", 1)[0].strip()
    return reward if len(reward) <= REWARD_WIDTH else reward[:REWARD_WIDTH - 1].rstrip() + "…"


def solved(proof: str) -> str:
    """``yes`` when a task's proof says a solver solves it, ``no`` when it says none does."""
    if not proof:
        return "-"
    return "no" if proof.lower().startswith("no ") else "yes"


def _wide_table(rows: list[dict]):
    from rich.table import Table

    table = Table(title="salctl domains and tasks")
    table.add_column("key", no_wrap=True)
    for col in ("obs", "act", "steps"):
        table.add_column(col, justify="right")
    table.add_column("reward", overflow="fold")
    table.add_column("success", overflow="fold")
    table.add_column("proven by", overflow="fold")
    for r in rows:
        table.add_row(
            r["key"], str(r["obs_dim"]), str(r["action_dim"]), str(r["max_episode_steps"]),
            r["reward"], r["success"], r["proof"],
        )
    return table
