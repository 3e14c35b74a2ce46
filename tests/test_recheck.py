"""bench/recheck.py's rank check: recomputed from a report's own cells, ties named."""

import importlib.util
from pathlib import Path


def _recheck():
    path = Path(__file__).parents[1] / "bench" / "recheck.py"
    spec = importlib.util.spec_from_file_location("recheck", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _cell(proc, value, steps, paper, **rank):
    return {"table": "table4", "task": "mw/a", "procedure": proc, "value": value,
            "env_steps_k": steps, "paper_value": paper, **rank}


def test_the_ranks_recomputed_from_the_cells_name_ties_and_catch_a_broken_one(capsys):
    recheck = _recheck()
    cells = [_cell("Single domain", 2.43, 20.0, 6.4), _cell("FK&MW(50/50)", 2.43, 20.0, 10.7),
             _cell("High FK", 0.0, None, 2.4)]
    (ranks,) = recheck.recheck_ranks(cells).values()
    assert ranks == {"first_ours": ["Single domain", "FK&MW(50/50)"],
                     "first_ours_env_steps": ["Single domain", "FK&MW(50/50)"],
                     "first_paper": ["High FK"], "as_paper": "no"}
    # A report that broke the tie by the labels' order is named.
    broken = {**ranks, "first_ours": ["FK&MW(50/50)"]}
    assert recheck._differs("table4 | mw/a", ranks, broken) == 1
    assert "first_ours: recomputed ['Single domain', 'FK&MW(50/50)'], report ['FK&MW(50/50)']" in capsys.readouterr().out
    # A control of ours (no paper value) and a procedure with no run rank nowhere.
    cells += [_cell("FK&MW(50/50), joint step", 1.0, 10.0, None), _cell("High MW", None, None, 1.0)]
    assert recheck.recheck_ranks(cells)["table4", "mw/a"] == ranks
    # The paper's first sharing our first place is a tie, not an agreement.
    cells[0]["paper_value"] = 1.0
    (ranks,) = recheck.recheck_ranks(cells).values()
    assert ranks["first_paper"] == ["Single domain"] and ranks["as_paper"] == "tied"


def test_a_cell_is_recomputed_seed_by_seed_and_a_changed_seed_is_named(capsys):
    recheck = _recheck()
    # (epoch, success, return, env steps, samples consumed), as bench/recheck.py loads them.
    runs = {"b": ("single-mw", 1, True), "a": ("single-mw", 0, True), "c": ("50-50", 0, True)}
    rows = {("a", "mw/a"): [(1, 0.5, 1.0, 10_000, 1_280_000), (2, 0.9, 2.0, 20_000, 2_560_000)],
            ("b", "mw/a"): [(1, 0.1, 1.0, 10_000, 1_280_000), (2, 0.4, 2.0, 20_000, 2_560_000)],
            ("c", "mw/a"): [(1, 1.0, 3.0, 10_000, 640_000)]}
    ours = recheck.recheck_cell({"task": "mw/a", "procedure": "Single domain"}, runs, rows)
    assert ours["per_seed"] == [{"seed": 0, "value": 2.56, "env_steps_k": 20.0},
                                {"seed": 1, "value": None, "env_steps_k": None}]
    assert (ours["seeds"], ours["seeds_reached"], ours["value"], ours["env_steps_k"]) == (2, 1, 2.56, 20.0)
    report = {**ours, "per_seed": [{"seed": 0, "value": 2.56, "env_steps_k": 20.0},
                                   {"seed": 1, "value": None, "env_steps_k": 10.0}]}
    assert recheck._differs("table4 | mw/a | Single domain", ours, report) == 1
    assert "per_seed: recomputed" in capsys.readouterr().out
    # Floats within the tolerance are the same; a seed missing from the report is not.
    close = {**ours, "per_seed": [{"seed": 0, "value": 2.56 + 1e-12, "env_steps_k": 20.0},
                                  {"seed": 1, "value": None, "env_steps_k": None}]}
    assert recheck._differs("x", ours, close) == 0
    assert recheck._differs("x", ours, {**ours, "per_seed": ours["per_seed"][:1]}) == 1
