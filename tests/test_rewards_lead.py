"""Every kitchen reward leads to its object: it rises along the scripted approach, before contact,
by at least 80% of what its Meta-World source reward rises on Meta-World's own scripted approach
(at least 0.3 where the source is not an MT10 task), and random actions earn less than the
approach (salctl/envs/approach.py; the measured table is in docs/domains.md)."""

from __future__ import annotations

import functools

import pytest

from salctl.envs.approach import SOURCES, approach_rise, required_rise

pytestmark = pytest.mark.sim

STEPS = 250
"""Long enough for every solver to reach its handle (the bottom-left burner's, the farthest,
at step 171)."""


@functools.cache
def _rise(key: str, version: str | None = None) -> dict:
    return approach_rise(key, seeds=(0,), steps=STEPS, reward_version=version)


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(SOURCES))
def test_the_kitchen_reward_rises_along_the_approach_as_its_source_does(key):
    source = SOURCES[key]
    source_rise = _rise(source)["rise"][0] if source.startswith("mw/") else None
    got = _rise(key)
    need = required_rise(key, source_rise)
    assert got["rise"][0] >= need, (key, got, source_rise)
    assert got["random_mean"][0] < got["approach"][0], got


@pytest.mark.slow
def test_reward_version_1_of_the_slide_cabinet_is_flat_on_the_approach():
    """The defect version 2 fixes: the first port's slide cabinet rises by a fraction of push."""
    push = _rise("mw/push-v3")["rise"][0]
    old = _rise("fk/slide-cabinet", "1")
    assert old["rise"][0] < 0.25 * push
    for fixed in ("2", "3", "4"):
        assert _rise("fk/slide-cabinet", fixed)["rise"][0] >= required_rise("fk/slide-cabinet", push)


def test_an_unknown_reward_version_is_one_line_naming_the_valid_ones():
    from salctl.envs import make_env
    from salctl.envs.fk import REWARD_VERSIONS
    from salctl.errors import SalctlError

    valid = ", ".join(REWARD_VERSIONS)
    with pytest.raises(SalctlError, match=rf"unknown fk reward version '9'; valid versions: {valid}$"):
        make_env("fk", "slide-cabinet", reward_version="9")
    with pytest.raises(SalctlError, match="unknown mw reward version '2'; valid versions: none"):
        make_env("mw", "reach-v3", reward_version="2")
