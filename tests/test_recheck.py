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
