"""`salctl tsne`: the paper's Figure 7 from a run's stored latents."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._options import DB_OPTION, seed_option
from salctl.cli._out import console, print_json


def tsne(
    run: str = typer.Option(..., "--run", help="Run id, or a prefix only it starts with (see `salctl runs list`)."),
    db: str = DB_OPTION,
    out: Path = typer.Option(Path("figures"), "--out", help="Directory for tsne-RUN_ID.png/.pdf/.json."),
    perplexity: float = typer.Option(30.0, "--perplexity", min=1.0, help="t-SNE perplexity (must be below the number of stored states)."),
    seed: int = seed_option(0, "t-SNE random state."),
    max_iter: int = typer.Option(1000, "--max-iter", min=250, help="t-SNE iterations."),
    json_out: bool = typer.Option(False, "--json", help="Print the written paths as a JSON list."),
) -> None:
    """t-SNE of the translation-layer and shared-trunk outputs after the first and the last epoch.

    The embeddings take the free cores (the cores less those the 1-minute load average says are busy), recorded in tsne-RUN_ID.json."""
    from salctl.db import ResultsDB
    from salctl.reports.tsne import TsneParams, draw
    from salctl.runids import resolve_run_id

    with ResultsDB(db, read_only=True) as store:
        paths = draw(store, resolve_run_id(store, run, db), out,
                     TsneParams(perplexity=perplexity, seed=seed, max_iter=max_iter))
    if json_out:
        print_json([str(p) for p in paths])
    else:
        for p in paths:
            console().print(f"wrote {p}")
