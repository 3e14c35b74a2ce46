import numpy as np
import pytest

from salctl.errors import SalctlError
from salctl.ratio import check_ratio, shares, split_batch


def test_fifty_fifty_is_constant():
    for p in (0.0, 0.3, 1.0):
        assert shares("50-50", ["mw", "fk"], p) == {"mw": 0.5, "fk": 0.5}


@pytest.mark.parametrize(
    "progress, ramp, fk",
    [(0.0, 1.0, 0.9), (0.5, 1.0, 0.7), (1.0, 1.0, 0.5), (0.25, 0.5, 0.7), (0.5, 0.5, 0.5), (0.9, 0.5, 0.5)],
)
def test_high_fk_moves_linearly_to_even(progress, ramp, fk):
    s = shares("high-fk", ["mw", "fk"], progress, ramp)
    assert s["fk"] == pytest.approx(fk)
    assert s["mw"] == pytest.approx(1 - fk)


def test_high_mw_mirrors_high_fk():
    a = shares("high-mw", ["mw", "fk"], 0.2)
    b = shares("high-fk", ["mw", "fk"], 0.2)
    assert a["mw"] == pytest.approx(b["fk"]) and a["fk"] == pytest.approx(b["mw"])


def test_split_batch_sums_and_rotates_remainders():
    counts = split_batch(64, {"mw": 0.9, "fk": 0.1}, {"mw": 10, "fk": 10}, step=0)
    assert counts["mw"].sum() == 58 and counts["fk"].sum() == 6  # 57.6 / 6.4, largest remainder
    assert counts["fk"].tolist() == [1] * 6 + [0] * 4
    later = split_batch(64, {"mw": 0.9, "fk": 0.1}, {"mw": 10, "fk": 10}, step=3)
    assert later["fk"].tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1, 0]
    total = np.zeros(10, int)
    for step in range(10):
        total += split_batch(64, {"mw": 0.9, "fk": 0.1}, {"mw": 10, "fk": 10}, step)["fk"]
    assert total.tolist() == [6] * 10  # evenly per task over a run


def test_zero_share_gives_zero_counts():
    counts = split_batch(32, {"mw": 1.0, "fk": 0.0}, {"mw": 4, "fk": 3})
    assert counts["fk"].sum() == 0 and counts["mw"].tolist() == [8, 8, 8, 8]


def test_bad_ratios_are_refused():
    with pytest.raises(SalctlError, match="unknown ratio '90-10'; valid ratios: 50-50, high-mw, high-fk"):
        check_ratio("90-10", ["mw", "fk"])
    with pytest.raises(SalctlError, match="needs a run with tasks of 'fk' and another domain"):
        check_ratio("high-fk", ["mw"])
    check_ratio("high-fk", ["mw", "fk"])


def test_batch_size_counts_per_domain_so_tasks_get_equal_samples():
    from salctl.ratio import batch_counts

    # The paper preset's 640 per domain: a single-domain run of the ten Meta-World tasks and a
    # two-domain 50-50 run of those and the ten kitchen tasks draw the same 64 per task.
    single = batch_counts(640, "50-50", {"mw": 10}, progress=0.3)
    both = batch_counts(640, "50-50", {"mw": 10, "fk": 10}, progress=0.3)
    assert single["mw"].tolist() == [64] * 10
    assert both["mw"].tolist() == both["fk"].tolist() == [64] * 10


def test_ratio_sets_each_domains_batch_size():
    from salctl.ratio import batch_counts

    start = batch_counts(640, "high-fk", {"mw": 10, "fk": 10}, progress=0.0)
    assert int(start["fk"].sum()) == 1152 and int(start["mw"].sum()) == 128
    end = batch_counts(640, "high-fk", {"mw": 10, "fk": 10}, progress=1.0)
    assert int(end["fk"].sum()) == int(end["mw"].sum()) == 640


def test_high_one_of_three_domains_gives_the_other_two_equal_halves_of_the_rest():
    """With three domains, ``high-<d>`` starts at 90% for ``d`` and 5% for each other domain,
    and moves linearly to a third each over the ramp."""
    doms = ["mw", "fk", "fetch"]
    start = shares("high-fetch", doms, 0.0)
    assert start == pytest.approx({"fetch": 0.9, "mw": 0.05, "fk": 0.05})
    half = shares("high-fetch", doms, 0.25, ramp=0.5)
    assert half["fetch"] == pytest.approx((0.9 + 1 / 3) / 2)
    assert half["mw"] == pytest.approx(half["fk"]) and sum(half.values()) == pytest.approx(1.0)
    assert shares("high-fetch", doms, 0.6, ramp=0.5) == pytest.approx(dict.fromkeys(doms, 1 / 3))
    assert shares("50-50", doms, 0.0) == pytest.approx(dict.fromkeys(doms, 1 / 3))
