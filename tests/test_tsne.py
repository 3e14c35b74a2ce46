"""`salctl tsne` from a real mini run's stored latents, and its error paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from salctl.db import ResultsDB
from salctl.presets import PRESETS


@pytest.mark.slow
def test_tsne_draws_four_panels_from_a_mini_run(cli, tmp_path):
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", "mw/pick-place-v3,fk/kettle", "--db", db,
              "--device", "cpu", "--json")
    assert res.code == 0, res.err
    run_id = json.loads(res.out)["run_id"]
    out = tmp_path / "fig"
    res = cli("tsne", "--run", run_id, "--db", db, "--out", str(out), "--perplexity", "4",
              "--seed", "3", "--json")
    assert res.code == 0, res.err
    paths = json.loads(res.out)
    assert [p.rsplit(".", 1)[1] for p in paths] == ["png", "pdf", "json"]
    import matplotlib.image

    img = matplotlib.image.imread(paths[0])
    assert img.shape[0] > 500 and img.shape[1] > 500
    assert (tmp_path / "fig" / f"tsne-{run_id}.pdf").stat().st_size > 1000
    meta = json.loads((out / f"tsne-{run_id}.json").read_text())
    assert meta["tsne"]["perplexity"] == 4.0 and meta["tsne"]["seed"] == 3
    assert meta["epochs"] == [1, 2]
    lat = np.load(meta["latents"][0])
    # 8 states per task (mini's latent_states), both domains, both latent spaces.
    assert sorted(set(lat["task"])) == ["fk/kettle", "mw/pick-place-v3"]
    assert lat["translation"].shape[0] == lat["trunk"].shape[0] == 16
    res = cli("tsne", "--run", run_id, "--db", db, "--out", str(out), "--perplexity", "40")
    assert res.code == 2 and "perplexity 40 needs more than 16 points" in res.err


def test_tsne_of_a_run_without_latents_says_how_to_get_them(cli, tmp_path):
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        cfg = PRESETS["mini"]
        run_id = store.create_run(cfg, alignment_ids={}, run_dir=str(tmp_path), device="cpu",
                                  versions={}, epochs_planned=2)
    res = cli("tsne", "--run", run_id, "--db", db, "--out", str(tmp_path))
    assert res.code == 2
    assert f"run {run_id} has no stored latents" in res.err and "salctl train" in res.err
    assert res.err.count("\n") == 1
