from pathlib import Path

import pytest
import yaml

from salctl.alignments import (
    ALIGNMENTS_DIR,
    dump_alignment,
    load_alignment,
    parse_alignment,
    random_alignment,
)
from salctl.envs.registry import paper_task_keys
from salctl.errors import SalctlError


def test_unique_has_twenty_ids():
    al = load_alignment("unique")
    assert len(al.groups(paper_task_keys())) == 20
    assert al.one_hot_index(["mw/reach-v3", "fk/kettle"]) == {"mw/reach-v3": 0, "fk/kettle": 1}


def test_manual_follows_the_table3_caption():
    al = load_alignment("manual")
    ids = al.ids
    assert ids["fk/slide-cabinet"] == ids["mw/drawer-close-v3"]
    assert ids["fk/kettle"] == ids["mw/pick-place-v3"]
    assert ids["fk/microwave"] == ids["fk/right-hinge-cabinet"] == ids["fk/left-hinge-cabinet"] == ids["mw/door-open-v3"]
    assert ids["fk/light-switch"] == ids["mw/push-v3"]
    burners = [ids[f"fk/{b}-burner"] for b in ("top-right", "top-left", "bottom-right", "bottom-left")]
    assert len(set(burners)) == 4  # the caption's reading: each burner unique
    shared = {i for i, keys in al.groups().items() if len(keys) > 1}
    assert len(shared) == 4 and len(al.groups(paper_task_keys())) == 14
    # One-hot slots of a run are compact, aligned tasks share one.
    slots = al.one_hot_index(paper_task_keys())
    assert sorted(set(slots.values())) == list(range(14))
    assert slots["fk/kettle"] == slots["mw/pick-place-v3"]


@pytest.mark.parametrize("seed", range(5))
def test_shipped_random_files_are_what_the_command_makes(seed):
    al = load_alignment(f"random-{seed}")
    made = random_alignment(seed)
    assert sorted(made) == sorted(paper_task_keys())
    assert {k: al.ids[k] for k in made} == made
    groups = al.groups(paper_task_keys())
    assert len(groups) == 10
    assert all(sorted(k[:2] for k in keys) == ["fk", "mw"] for keys in groups.values())


def test_random_pairings_differ_by_seed():
    assert random_alignment(0) != random_alignment(1)
    assert random_alignment(7) == random_alignment(7)


def _write(tmp_path: Path, ids: dict, name="x.yaml") -> str:
    p = tmp_path / name
    p.write_text(yaml.safe_dump({"ids": ids}))
    return str(p)


def test_errors_name_file_key_and_problem(tmp_path):
    good = dict(load_alignment("unique").ids)
    bad_task = {**good, "mw/fly-v3": 3}
    with pytest.raises(SalctlError, match=r"x\.yaml: unknown task 'mw/fly-v3'"):
        load_alignment(_write(tmp_path, bad_task))
    absent = {**good, "shelf/reach": 0}  # a three-domain file without its plugin installed
    with pytest.raises(SalctlError, match=r"x\.yaml: task 'shelf/reach' is of domain 'shelf', "
                                          r"which is not installed \(domains: mw, fk[,;]"):
        load_alignment(_write(tmp_path, absent))
    missing = dict(good)
    del missing["fk/kettle"]
    with pytest.raises(SalctlError, match=r"x\.yaml: missing task 'fk/kettle'"):
        load_alignment(_write(tmp_path, missing))
    with pytest.raises(SalctlError, match=r"x\.yaml: mw/push-v3: ID 1\.5 is not an integer"):
        load_alignment(_write(tmp_path, {**good, "mw/push-v3": 1.5}))
    with pytest.raises(SalctlError, match=r"x\.yaml: mw/push-v3: ID -1 is negative"):
        load_alignment(_write(tmp_path, {**good, "mw/push-v3": -1}))
    with pytest.raises(SalctlError, match="is not an integer"):
        load_alignment(_write(tmp_path, {**good, "mw/push-v3": True}))
    p = tmp_path / "broken.yaml"
    p.write_text("ids:\n  mw/reach-v3: [1\n")
    with pytest.raises(SalctlError, match=r"broken\.yaml: YAML syntax error at line \d"):
        load_alignment(str(p))
    with pytest.raises(SalctlError, match="unknown alignment 'nope'; shipped: manual"):
        load_alignment("nope")
    with pytest.raises(SalctlError, match="alignment file not found"):
        load_alignment(str(tmp_path / "absent.yaml"))


def test_dump_round_trips():
    made = random_alignment(3)
    al = parse_alignment(dump_alignment("r", "d", made), "mem", "r")
    assert {k: al.ids[k] for k in made} == made and al.name == "r"


def test_shipped_files_exist():
    assert {p.name[:-5] for p in ALIGNMENTS_DIR.iterdir() if p.name.endswith(".yaml")} == {
        "unique", "manual", *(f"random-{i}" for i in range(5))
    }


def test_a_key_given_twice_is_refused_naming_the_key_and_the_file(tmp_path, cli):
    text = _write(tmp_path, load_alignment("unique").ids)
    lines = Path(text).read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.strip().startswith("mw/push-v3:"))
    p = tmp_path / "twice.yaml"  # push given a second ID further down: PyYAML kept the last
    p.write_text("\n".join([*lines, lines[at].replace(": 1", ": 7")]) + "\n")
    with pytest.raises(SalctlError, match=rf"twice\.yaml: key 'mw/push-v3' is given twice \(lines {at + 1} and {len(lines) + 1}\)"):
        load_alignment(str(p))
    p.write_text("name: a\nname: b\nids: {}\n")  # at the top level too
    res = cli("alignment", "show", str(p))
    assert res.code == 2 and "twice.yaml: key 'name' is given twice" in res.err and res.err.count("\n") == 1
    for name in ("unique", "manual", *(f"random-{i}" for i in range(5))):
        load_alignment(name)  # the shipped files name each key once
    merged = tmp_path / "merged.yaml"  # a merge key's values may be overridden, as YAML means
    merged.write_text("base: &b {a: 1, b: 2}\nother: {<<: *b, a: 3}\n")
    from salctl.yamlio import safe_load

    assert safe_load(merged.read_text(), str(merged))["other"] == {"a": 3, "b": 2}
