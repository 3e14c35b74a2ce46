"""Matching an affinity matrix into an alignment (salctl/infer/matching.py), and its file."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from salctl.alignments import parse_alignment
from salctl.errors import SalctlError
from salctl.infer.matching import ids_from_groups, match, pairs_of, z_scores
from salctl.infer.output import inferred_yaml, plot_matrix

MW = [f"mw/{t}" for t in ("reach-v3", "push-v3", "pick-place-v3", "door-open-v3")]
FK = [f"fk/{t}" for t in ("microwave", "kettle", "light-switch", "slide-cabinet")]


def planted(tasks, pairs, rng, strength=3.0):
    m = rng.normal(0.0, 1.0, (len(tasks), len(tasks)))
    for a, b in pairs:
        i, j = tasks.index(a), tasks.index(b)
        m[i, j] += strength
        m[j, i] += strength
    return m


def test_two_domains_recover_a_planted_pairing_and_drop_weak_pairs():
    tasks = MW + FK
    truth = [("mw/reach-v3", "fk/kettle"), ("mw/push-v3", "fk/light-switch"),
             ("mw/door-open-v3", "fk/microwave")]  # pick-place and slide-cabinet: no partner
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = planted(tasks, truth, rng, strength=6.0)
        groups = match(tasks, m, threshold=1.0)
        assert sorted(map(tuple, groups)) == sorted(truth)
    # A threshold above every pair leaves every task its own ID.
    assert match(tasks, m, threshold=50.0) == []


def test_hungarian_beats_greedy_on_two_domains():
    tasks = ["mw/reach-v3", "mw/push-v3", "fk/microwave", "fk/kettle"]
    m = np.zeros((4, 4))
    # Greedy would take reach~microwave (10) and leave push~kettle (0): total 10.
    # The optimum is reach~kettle (9) + push~microwave (9): total 18.
    for (i, j), v in {(0, 2): 10.0, (0, 3): 9.0, (1, 2): 9.0, (1, 3): 0.0}.items():
        m[i, j] = m[j, i] = v
    groups = match(tasks, m, threshold=-10.0)
    assert sorted(map(tuple, groups)) == [("mw/push-v3", "fk/microwave"), ("mw/reach-v3", "fk/kettle")]


def test_three_domains_group_at_most_one_task_per_domain():
    tasks = ["a/x", "a/y", "b/x", "b/y", "c/x", "c/y"]
    m = np.zeros((6, 6))
    strong = [(0, 2), (0, 4), (2, 4), (1, 3)]  # a/x~b/x~c/x, a/y~b/y; c/y alone
    for i, j in strong:
        m[i, j] = m[j, i] = 5.0
    m[0, 1] = m[1, 0] = 99.0  # same domain: never joins
    groups = match(tasks, m, threshold=0.5)
    assert groups == [["a/x", "b/x", "c/x"], ["a/y", "b/y"]]


def test_z_scores_ignore_within_domain_entries_and_reject_one_domain():
    tasks = ["mw/reach-v3", "mw/push-v3", "fk/kettle"]
    m = np.array([[100.0, 100.0, 1.0], [100.0, 100.0, 3.0], [1.0, 3.0, 100.0]])
    z = z_scores(tasks, m)
    assert np.isnan(z[0, 1]) and z[1, 2] == pytest.approx(1.0) and z[0, 2] == pytest.approx(-1.0)
    with pytest.raises(SalctlError, match="one domain"):
        z_scores(["mw/reach-v3", "mw/push-v3"], np.zeros((2, 2)))
    with pytest.raises(SalctlError, match="NaN"):
        match(tasks, np.full((3, 3), np.nan), 1.0)


def test_ids_give_groups_one_id_and_every_other_task_its_own():
    tasks = MW + FK
    ids = ids_from_groups(tasks, [["mw/push-v3", "fk/light-switch"]])
    assert ids["mw/push-v3"] == ids["fk/light-switch"]
    others = [v for k, v in ids.items() if k not in ("mw/push-v3", "fk/light-switch")]
    assert len(set(others)) == len(others) and ids["mw/push-v3"] not in others
    assert "fk/top-left-burner" in ids  # registered tasks outside the run get IDs too


def test_the_file_is_a_valid_alignment_that_keeps_its_evidence(tmp_path):
    tasks = MW + FK
    m = planted(tasks, [("mw/push-v3", "fk/light-switch")], np.random.default_rng(1), 8.0)
    groups = match(tasks, m, 2.0)
    text = inferred_yaml("inferred-latent", "latent", "abc123", tasks, m, groups,
                         pairs_of(tasks, m, groups), 2.0, {"epoch": 2})
    al = parse_alignment(text, "x.yaml", "x")
    assert al.ids["mw/push-v3"] == al.ids["fk/light-switch"]
    ev = yaml.safe_load(text)["inferred"]
    assert ev["method"] == "latent" and ev["run"] == "abc123" and ev["epoch"] == 2
    assert ev["tasks"] == tasks and np.allclose(ev["matrix"], m, atol=1e-6)
    assert ev["pairs"][0]["tasks"] == ["mw/push-v3", "fk/light-switch"]
    png = plot_matrix(tmp_path / "m.png", tasks, m, groups, "latent")
    assert png.stat().st_size > 10_000
