import pytest

from salctl.envs import DOMAINS, all_task_keys, parse_task_keys, split_key
from salctl.errors import SalctlError

ALL_TASK_KEYS = all_task_keys()


def test_two_domains_of_ten_tasks():
    assert list(DOMAINS)[:2] == ["mw", "fk"]  # built in, first; installed plugins follow
    assert all(len(DOMAINS[d].tasks) == 10 for d in ("mw", "fk"))
    assert len(set(ALL_TASK_KEYS)) == sum(len(d.tasks) for d in DOMAINS.values())
    assert ALL_TASK_KEYS[0] == "mw/reach-v3" and ALL_TASK_KEYS[10] == "fk/microwave"


def test_parse_task_keys_orders_and_validates():
    assert parse_task_keys("fk/kettle, mw/push-v3") == ("mw/push-v3", "fk/kettle")
    assert parse_task_keys(None) == ALL_TASK_KEYS
    with pytest.raises(SalctlError, match="task keys given twice: mw/push-v3"):
        parse_task_keys("mw/push-v3,mw/push-v3")


@pytest.mark.parametrize(
    "key, message",
    [
        ("xx/reach-v3", "unknown domain 'xx'; valid domains: mw, fk"),
        ("mw/reach", "unknown task 'reach' in domain 'mw'; valid tasks: reach-v3, push-v3"),
        ("fk/oven", "unknown task 'oven' in domain 'fk'; valid tasks: microwave"),
        ("reach-v3", "must be written domain/task"),
    ],
)
def test_unknown_names_list_the_valid_ones(key, message):
    with pytest.raises(SalctlError) as e:
        split_key(key)
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_every_subpackage_is_in_the_wheel():
    """pyproject lists the packages explicitly (the alignments data package is mapped from the
    top-level folder): a new subpackage missing from the list would be missing from a wheel."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "salctl").rglob("__init__.py")}
    assert found | {"salctl._alignments"} == listed
