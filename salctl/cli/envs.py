"""`salctl envs`: the tasks of both domains."""

from __future__ import annotations

import typer

from salctl.cli._out import console, print_json


def envs(
    json_out: bool = typer.Option(False, "--json", help="Print a JSON list instead of a table."),
) -> None:
    """List every task of every domain: sizes, episode length, reward function, success rule,
    and how the task is proven solvable (scripted solves; docs/domains.md)."""
    from salctl.envs import describe_tasks

    rows = describe_tasks()
    if json_out:
        print_json(rows)
        return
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
    console().print(table)
