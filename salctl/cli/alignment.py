"""`salctl alignment`: show shipped or custom task-ID alignments, make random ones."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._out import console, print_json

app = typer.Typer(help="Task-ID alignments (paper sections 4.3-4.4).", no_args_is_help=True)


@app.command("show")
def show(
    name: str = typer.Argument(..., help="A shipped alignment (unique, manual, random-0..4) or a YAML path."),
    json_out: bool = typer.Option(False, "--json", help="Print {task key: ID} as JSON."),
) -> None:
    """Print the ID table of an alignment, tasks that share an ID side by side."""
    from salctl.alignments import load_alignment
    from salctl.envs.registry import DOMAINS

    al = load_alignment(name)
    if json_out:
        print_json({"name": al.name, "path": al.path, "ids": al.ids, "groups": al.groups()})
        return
    from rich.table import Table

    table = Table(title=f"alignment {al.name} ({len(al.groups())} distinct IDs)", caption=al.path)
    table.add_column("ID", justify="right")
    for d in DOMAINS.values():
        table.add_column(f"{d.label} ({d.name})")
    for i, keys in al.groups().items():
        cells = [", ".join(k.split("/", 1)[1] for k in keys if k.split("/", 1)[0] == d.name)
                 for d in DOMAINS.values()]
        table.add_row(str(i), *cells)
    out = console()
    out.print(table)
    if al.description:
        out.print(al.description)


@app.command("random")
def random(
    seed: int = typer.Option(..., "--seed", help="Seed of the permutation."),
    out: Path | None = typer.Option(None, "--out", help="Write the YAML here instead of stdout."),
) -> None:
    """Make a seeded random one-to-one pairing of the first two domains' tasks, Meta-World's and the kitchen's (paper 4.3, appendix G)."""
    from salctl.alignments import dump_alignment, random_alignment
    from salctl.envs.registry import DOMAINS

    first, second = list(DOMAINS.values())[:2]
    text = dump_alignment(
        f"random-{seed}",
        f"Seeded random one-to-one pairing of {first.label} and {second.label} tasks "
        f"(salctl alignment random --seed {seed}).",
        random_alignment(seed, first.name, second.name),
    )
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text)
        typer.echo(f"wrote {out}", err=True)
