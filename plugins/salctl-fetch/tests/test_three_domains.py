"""Three robot domains in one run: Meta-World, the kitchen and Fetch, through salctl's command
line with the plugin installed: the shipped three-domain alignment, a ``high-fetch`` schedule,
every architecture, a table per domain, t-SNE with three domains, and an alignment inferred
from a three-domain run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from salctl.alignments import load_alignment
from salctl.envs.registry import DOMAINS

HERE = Path(__file__).resolve().parents[1]
MANUAL = HERE / "alignments" / "manual-fetch.yaml"
TRIPLE = "mw/push-v3,fk/light-switch,fetch/push"


@pytest.fixture(autouse=True)
def installed():
    if "fetch" not in DOMAINS:
        pytest.fail("salctl-fetch is not installed: pip install -e plugins/salctl-fetch")


def salctl(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "salctl", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_the_three_domain_alignment_joins_each_fetch_task_with_its_partners():
    ids = load_alignment(str(MANUAL)).ids
    assert ids["fetch/push"] == ids["mw/push-v3"] == ids["fk/light-switch"]
    assert ids["fetch/pick-and-place"] == ids["mw/pick-place-v3"] == ids["fk/kettle"]
    assert ids["fetch/reach"] == ids["mw/reach-v3"]
    assert ids["fk/microwave"] == ids["mw/door-open-v3"]  # salctl's manual pairs, kept
    others = [v for k, v in ids.items() if k != "fetch/slide"]
    assert ids["fetch/slide"] not in others


def test_sal_and_every_baseline_train_on_three_domains_and_report_each(tmp_path):
    db = str(tmp_path / "r.db")
    common = ("--config", "mini", "--epochs", "1", "--device", "cpu", "--db", db, "--json")
    res = salctl("train", "--tasks", TRIPLE, "--alignment", str(MANUAL), "--ratio", "high-fetch",
                 *common, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    run_id = json.loads(res.stdout)["run_id"]
    show = json.loads(salctl("runs", "show", run_id, "--db", db, "--json", cwd=tmp_path).stdout)
    # high-fetch: 90/5/5 at the start, moving to thirds over the run (the epoch's mean here).
    shares = show["epochs"][0]["shares"]
    assert shares["fetch"] > shares["mw"] + 0.1 and shares["mw"] == pytest.approx(shares["fk"])
    assert sum(shares.values()) == pytest.approx(1.0)
    for arch in ("pad-heads", "pad-max", "trans-max"):
        res = salctl("train", "--arch", arch, "--tasks", TRIPLE, *common, cwd=tmp_path)
        assert res.returncode == 0, (arch, res.stderr)
    res = salctl("train", "--arch", "single", "--tasks", "fetch/push", *common, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = salctl("train", "--arch", "single", "--tasks", TRIPLE, *common, cwd=tmp_path)
    assert res.returncode != 0 and "trains one domain" in res.stderr.strip().splitlines()[-1]

    tables = salctl("report", "tables", "--db", db, "--format", "json", cwd=tmp_path)
    assert tables.returncode == 0, tables.stderr
    rows = json.loads(tables.stdout)
    assert {"table4", "table5", "table-fetch"} <= {r["table"] for r in rows}
    fetch_cols = {r["procedure"] for r in rows if r["table"] == "table-fetch"}
    names = {c.split(",")[0].split(" (")[0] for c in fetch_cols}  # labels without their notes
    assert {"High FE", "Single domain", "pad-max / MTA / 50-50"} <= names

    out = tmp_path / "fig"
    tsne = salctl("tsne", "--run", run_id, "--db", db, "--out", str(out), "--perplexity", "5",
                  "--json", cwd=tmp_path)
    assert tsne.returncode == 0, tsne.stderr
    import numpy as np

    meta = next(Path(p) for p in json.loads(tsne.stdout) if p.endswith(".json"))
    for latents in json.loads(meta.read_text())["latents"]:
        assert set(np.load(latents)["domain"].astype(str)) == {"mw", "fk", "fetch"}


def test_an_alignment_is_inferred_from_a_three_domain_run(tmp_path):
    db = str(tmp_path / "u.db")
    res = salctl("train", "--config", "mini", "--alignment", "unique", "--tasks",
                 "mw/reach-v3,mw/push-v3,fk/light-switch,fk/kettle,fetch/reach,fetch/push",
                 "--epochs", "2", "--device", "cpu", "--db", db, "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    run_id = json.loads(res.stdout)["run_id"]
    out = tmp_path / "inferred.yaml"
    res = salctl("alignment", "infer", "--run", run_id, "--db", db, "--out", str(out),
                 "--threshold", "0", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    inferred = load_alignment(str(out)).ids
    assert {"fetch/reach", "fetch/push"} <= set(inferred)
    # A group holds at most one task of each domain; some group spans domains at z >= 0.
    groups: dict[int, list[str]] = {}
    for key in ("mw/reach-v3", "mw/push-v3", "fk/light-switch", "fk/kettle", "fetch/reach",
                "fetch/push"):
        groups.setdefault(inferred[key], []).append(key.split("/")[0])
    assert all(len(ds) == len(set(ds)) for ds in groups.values())
    assert any(len(ds) > 1 for ds in groups.values())
