"""`salctl alignment`: show shipped or custom task-ID alignments, make random ones."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._options import DB_OPTION, json_option, seed_option
from salctl.cli._out import console, print_json

app = typer.Typer(rich_markup_mode="markdown", help="Task-ID alignments (paper sections 4.3-4.4).", no_args_is_help=True)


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
    seed: int = seed_option(..., "Seed of the permutation."),
    out: Path | None = typer.Option(None, "--out", help="Write the YAML here instead of stdout."),
    json_out: bool = json_option("Print {name, description, ids, out} as JSON instead of the YAML (written to --out all the same)."),
) -> None:
    """Make a seeded random one-to-one pairing of the first two domains' tasks, Meta-World's and the kitchen's (paper 4.3, appendix G)."""
    from salctl.alignments import dump_alignment, random_alignment
    from salctl.envs.registry import DOMAINS

    first, second = list(DOMAINS.values())[:2]
    name = f"random-{seed}"
    description = (f"Seeded random one-to-one pairing of {first.label} and {second.label} tasks "
                   f"(salctl alignment random --seed {seed}).")
    ids = random_alignment(seed, first.name, second.name)
    text = dump_alignment(name, description, ids)
    if out is not None:
        out.write_text(text)
    if json_out:
        print_json({"name": name, "description": description, "ids": ids,
                    "out": None if out is None else str(out)})
    elif out is None:
        typer.echo(text, nl=False)
    else:
        typer.echo(f"wrote {out}", err=True)


@app.command("infer")
def infer(
    run: str = typer.Option(..., "--run", help="A run trained with unique IDs, its id or a prefix only it starts with (see `salctl runs list`); its first epochs are enough."),
    db: str = DB_OPTION,
    method: str = typer.Option("transfer", "--method", help="transfer: within each domain, the return of task k acting with task i's ID, matched across domains by graph matching (paper 5.3); latent: CKA of the shared trunk's outputs along each task's episodes; affinity: TAG's lookahead affinity, measured during training (train.affinity_every > 0; train.affinity_space: action, within each domain and graph-matched, or parameters)."),
    window: str = typer.Option("epoch", "--window", help="affinity: average the TAG measurements of the run's newest epoch (epoch), when the critics know their tasks best, or of the whole run (run)."),
    threshold: float = typer.Option(1.0, "--threshold", help="A pair can share an ID when its affinity stands this many standard deviations above the mean cross-domain pair."),
    out: Path = typer.Option(..., "--out", help="The alignment YAML to write (usable as --alignment FILE)."),
    plot: Path | None = typer.Option(None, "--plot", help="Also draw the matrix as a labelled heatmap (PNG)."),
    json_out: bool = typer.Option(False, "--json", help="Print the pairs and the IDs as JSON."),
) -> None:
    """Infer which tasks of different domains should share a task ID, from a run's data (paper 5.1's open problem): a one-to-one matching where the affinity is high enough, unique IDs elsewhere."""
    import os

    from salctl.db import ResultsDB
    from salctl.infer import infer_from_run
    from salctl.infer.output import plot_matrix
    from salctl.runids import resolve_run_id

    with ResultsDB(db, read_only=True) as store:
        run = resolve_run_id(store, run, db)
        res = infer_from_run(store, run, method, threshold, window=window)
    name = out.name.rsplit(".", 1)[0]
    text = res.yaml(name)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, out)
    if plot is not None:
        plot_matrix(plot, res.evidence.tasks, res.evidence.matrix, res.groups,
                    f"{method}: task affinities of run {run} (boxed: inferred pairs)")
    if json_out:
        import yaml

        print_json({"run": run, "method": method, "out": str(out),
                    "plot": None if plot is None else str(plot),
                    "pairs": [{"tasks": [p.a, p.b], "affinity": p.affinity, "z": p.z} for p in res.pairs],
                    "ids": yaml.safe_load(text)["ids"]})
        return
    c = console()
    for p in res.pairs:
        c.print(f"{p.a} ~ {p.b}  (affinity {p.affinity:.4g}, z {p.z:.2f})")
    if not res.pairs:
        c.print(f"no pair reaches z >= {threshold:g}: every task keeps its own ID")
    c.print(f"wrote {out}" + ("" if plot is None else f" and {plot}"))
