"""A third domain added without editing salctl: a package that registers it through the
``salctl.domains`` entry point, then envs, train, report and tsne work with it unchanged.

The plugin is ``tests/toy_domain.py`` (a point mass with its own observation and action sizes)
and the installed metadata in ``tests/plugin_site/``, put on the path of a subprocess only, so
the rest of the suite sees the two built-in domains.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from salctl.envs.registry import DOMAINS, Domain, register_domain
from salctl.errors import SalctlError

TESTS = Path(__file__).resolve().parent
SITE = TESTS / "plugin_site"


def salctl(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SITE), str(TESTS)])}
    return subprocess.run(
        [sys.executable, "-m", "salctl", *args], capture_output=True, text=True, env=env,
        cwd=cwd, timeout=600,
    )


@pytest.mark.slow
def test_a_plugin_domain_trains_with_sal_on_three_domains_and_appears_in_every_report(tmp_path):
    envs = salctl("envs", "--json", cwd=tmp_path)
    assert envs.returncode == 0, envs.stderr
    toy = [r for r in json.loads(envs.stdout) if r["domain"] == "toy"]
    assert [(r["task"], r["obs_dim"], r["action_dim"]) for r in toy] == [
        ("left", 5, 3), ("right", 5, 3), ("up", 5, 3)
    ]

    db = str(tmp_path / "r.db")
    tasks = "mw/reach-v3,fk/microwave,toy/left,toy/up"
    train = salctl("train", "--config", "mini", "--tasks", tasks, "--alignment", "unique",
                   "--db", db, "--device", "cpu", "--json", cwd=tmp_path)
    assert train.returncode == 0, train.stderr
    run_id = json.loads(train.stdout)["run_id"]
    assert set(json.loads(train.stdout)["final"]) == set(tasks.split(","))

    show = json.loads(salctl("runs", "show", run_id, "--db", db, "--json", cwd=tmp_path).stdout)
    # 50-50 generalised to three domains: a third of each gradient step's samples each.
    shares = show["epochs"][-1]["shares"]
    assert shares == pytest.approx({"mw": 1 / 3, "fk": 1 / 3, "toy": 1 / 3})
    assert show["epochs"][-1]["tasks"]["toy/up"]["samples_updated"] > 0

    tables = salctl("report", "tables", "--db", db, "--format", "json", cwd=tmp_path)
    assert tables.returncode == 0, tables.stderr
    rows = json.loads(tables.stdout)
    assert {"table1", "table4", "table5", "table-toy", "success"} <= {r["table"] for r in rows}
    assert {r["task"] for r in rows if r["table"] == "table-toy"} >= {"toy/left", "toy/up"}
    assert "iqm:toy" in {r["task"] for r in rows if r["table"] == "success"}
    labels = {r["procedure"] for r in rows if r["table"] == "table-toy"}
    assert labels == {"TOY&FK&MW(33.3/33.3/33.3)"}

    out = tmp_path / "fig"
    curves = salctl("report", "curves", "--db", db, "--out", str(out), cwd=tmp_path)
    assert curves.returncode == 0, curves.stderr
    assert (out / "curves_toy.png").stat().st_size > 0 and (out / "curves_all.png").exists()

    tsne = salctl("tsne", "--run", run_id, "--db", db, "--out", str(out), "--perplexity", "5",
                  "--json", cwd=tmp_path)
    assert tsne.returncode == 0, tsne.stderr
    written = [Path(p) for p in json.loads(tsne.stdout)]
    assert any(p.suffix == ".png" and p.stat().st_size > 0 for p in written)
    meta = json.loads(next(p for p in written if p.suffix == ".json").read_text())
    import numpy as np

    for latents in meta["latents"]:  # the states the figure embeds, each with its domain
        assert "toy" in set(np.load(latents)["domain"].astype(str))


def test_register_domain_refuses_a_taken_name_or_bad_record():
    before = list(DOMAINS)
    with pytest.raises(SalctlError, match="name 'mw' is already used by domain 'mw'"):
        register_domain(Domain(name="mw", title="x", tasks=("a",), obs_dim=2, action_dim=1,
                               goal_dim=0, module="x", short="X", table="t-x"))
    with pytest.raises(SalctlError, match="short 'MW' is already used"):
        register_domain(Domain(name="other", title="x", tasks=("a",), obs_dim=2, action_dim=1,
                               goal_dim=0, module="x", short="MW"))
    with pytest.raises(SalctlError, match="needs distinct task names"):
        Domain(name="dup", title="x", tasks=("a", "a"), obs_dim=2, action_dim=1, goal_dim=0,
               module="x")
    with pytest.raises(SalctlError, match="must be lower-case"):
        Domain(name="Bad Name", title="x", tasks=("a",), obs_dim=2, action_dim=1, goal_dim=0,
               module="x")
    assert list(DOMAINS) == before


def test_a_broken_plugin_is_skipped_with_a_one_line_warning(tmp_path, monkeypatch):
    from importlib import metadata

    import salctl.envs.registry as registry

    class Broken:
        name, value = "broken", "nowhere:DOMAIN"

        def load(self):
            raise ModuleNotFoundError("No module named 'nowhere'")

    before = list(DOMAINS)
    monkeypatch.setattr(metadata, "entry_points", lambda group: [Broken()])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        registry._load_plugins()
    assert [str(w.message) for w in caught] == [
        "salctl: domain plugin 'broken' (nowhere:DOMAIN) not loaded: No module named 'nowhere'"
    ]
    assert list(DOMAINS) == before


def test_a_plugin_brings_its_scripted_solvers_through_its_module(tmp_path):
    """``scripted_policy(domain, task)`` finds a plugin domain's ``scripted_policy(task)``;
    a domain without one is one line naming the domains that have solvers."""
    code = (
        "import sys\n"
        "from salctl.envs import make_env, scripted_policy\n"
        "from salctl.envs.registry import DOMAINS\n"
        "from salctl.envs.scripted import run_episode\n"
        "from salctl.errors import SalctlError\n"
        "ep = run_episode(make_env('toy', 'up', seed=0, max_episode_steps=30),\n"
        "                 scripted_policy('toy', 'up').get_action, 0)\n"
        "print('solved', ep.first_success)\n"
        "import toy_domain\n"
        "del toy_domain.scripted_policy\n"
        "try:\n"
        "    scripted_policy('toy', 'up')\n"
        "except SalctlError as e:\n"
        "    print('refused', e)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SITE), str(TESTS)])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    solved, refused = done.stdout.strip().splitlines()
    assert solved.startswith("solved ") and int(solved.split()[1]) <= 10
    assert "no scripted solvers for domain 'toy'" in refused and "mw, fk" in refused


def test_a_plugin_imported_before_salctl_is_registered_whole_and_without_a_warning(tmp_path):
    """The plugin module imports `Domain` from the registry; imported first, it must still be
    whole when the registry loads its entry point (on the first read of DOMAINS)."""
    code = ("import warnings\nwarnings.simplefilter('error')\nimport toy_domain\n"
            "from salctl.envs.registry import DOMAINS\n"
            "assert DOMAINS['toy'] is toy_domain.DOMAIN, list(DOMAINS)\n"
            "print(','.join(DOMAINS))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SITE), str(TESTS)])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    names = done.stdout.strip().split(",")  # the built-ins first; installed plugins after
    assert names[:2] == ["mw", "fk"] and "toy" in names[2:]
