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


def test_tsne_colours_by_shared_id_and_shapes_by_domain():
    """Figure 7 asks whether tasks of one shared ID share latents: one colour per ID across
    domains, one marker per domain, the legends beside the panels with the states per task."""
    import matplotlib.colors
    import matplotlib.pyplot as plt
    from matplotlib.markers import MarkerStyle

    from salctl.reports.tsne import TsneParams, figure

    ids = {"mw/reach-v3": 0, "mw/drawer-close-v3": 5, "fk/microwave": 3, "fk/slide-cabinet": 5}
    rng = np.random.default_rng(0)
    tasks = np.repeat(list(ids), 12)
    data = {e: {"translation": rng.normal(size=(48, 6)), "trunk": rng.normal(size=(48, 6)),
                "task": tasks, "domain": np.array([t.split("/")[0] for t in tasks])} for e in (1, 8)}
    run = {"run_id": "r0", "arch": "sal", "alignment": "manual", "ratio": "50-50", "seed": 0,
           "tasks": list(ids), "alignment_ids": ids}
    fig = figure(run, data, TsneParams(perplexity=5, max_iter=250))
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.collections]
    assert len(panels) == 4
    for ax in panels:
        points = {c.get_label(): c for c in ax.collections}
        assert sorted(points) == sorted(ids)
        colour = {t: tuple(c.get_facecolor()[0][:3]) for t, c in points.items()}
        # The two tasks of ID 5, one per domain, share a colour; tasks of other IDs do not.
        assert matplotlib.colors.same_color(colour["mw/drawer-close-v3"], colour["fk/slide-cabinet"])
        assert len({colour[t] for t in ("mw/reach-v3", "fk/microwave", "fk/slide-cabinet")}) == 3
        for t, c in points.items():  # circles Meta-World, triangles the kitchen
            m = MarkerStyle("o" if t.startswith("mw/") else "^")
            want = m.get_path().transformed(m.get_transform()).vertices
            assert np.allclose(c.get_paths()[0].vertices, want), t
            assert len(c.get_offsets()) == 12
    assert len(fig.legends) == 2 and not any(ax.get_legend() for ax in fig.axes)
    texts = [t.get_text() for lg in fig.legends for t in [lg.get_title(), *lg.get_texts()]]
    assert "ID 5: mw/drawer-close-v3\n  fk/slide-cabinet" in texts
    assert "colour: shared task ID\nn = 12 states per task" in texts
    assert {"Meta-World", "Franka Kitchen"} <= set(texts)
    title = fig.get_suptitle()
    assert "epochs 1 and 8" in title and "perplexity 5" in title
    boxes = [lg.get_window_extent() for lg in fig.legends] + [fig._suptitle.get_window_extent()]
    for i, box in enumerate(boxes):
        assert all(not box.overlaps(ax.get_window_extent()) for ax in fig.axes)
        assert all(not box.overlaps(other) for other in boxes[i + 1:])
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1
    plt.close(fig)
