import dataclasses

import pytest

from salctl.config import RunConfig
from salctl.errors import SalctlError
from salctl.presets import PRESETS, load_config


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_round_trip_through_json(name):
    cfg = PRESETS[name]
    assert RunConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.config_hash() == RunConfig.from_dict(cfg.to_dict()).config_hash()


def test_yaml_overrides_fields(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("preset: cpu\narch: pad-max\ntrain: {epochs: 3, ratio_ramp: 1}\nnet: {trunk_hidden: [64, 64]}\n")
    cfg = load_config(str(p))
    assert cfg.arch == "pad-max" and cfg.preset == "cpu"
    assert cfg.train.epochs == 3 and cfg.train.ratio_ramp == 1.0
    assert cfg.net.trunk_hidden == (64, 64)
    assert cfg.sac == PRESETS["cpu"].sac
    assert dataclasses.replace(cfg, arch="sal").config_hash() != cfg.config_hash()


@pytest.mark.parametrize(
    "text, message",
    [
        ("train: {epoch: 3}\n", "unknown key train.epoch"),
        ("colour: red\n", "unknown key 'colour'"),
        ("train: {epochs: three}\n", "train.epochs must be a int"),
        ("net: {trunk_hidden: 5}\n", "net.trunk_hidden must be a list of integers"),
        ("sac: {compile: on}\n", r"sac.compile must be a str, got True \(YAML reads on, off"),
        ("preset: huge\n", "unknown preset 'huge'"),
        ("train: [1\n", "YAML syntax error"),
        ("train: {epochs: 3}\nseed: 1\ntrain: {epochs: 5}\n",
         r"bad\.yaml: key 'train' is given twice \(lines 1 and 3\)"),
        ("train: {epochs: 3, warmup_steps: 0, epochs: 5}\n", r"bad\.yaml: key 'epochs' is given twice"),
    ],
)
def test_bad_config_files_are_refused(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(SalctlError, match=message):
        load_config(str(p))


def test_unknown_preset_name():
    with pytest.raises(SalctlError, match="unknown config 'tiny'; presets: mini, cpu, paper, paper-proto"):
        load_config("tiny")


def test_single_defaults_to_one_hot_task_ids_and_others_to_manual(tmp_path):
    from salctl.presets import make_config

    fk = ("fk/microwave", "fk/right-hinge-cabinet")
    assert make_config(PRESETS["mini"], arch="single", tasks=fk).alignment == "unique"
    assert make_config(PRESETS["mini"], tasks=fk).alignment == "manual"
    assert make_config(PRESETS["mini"], arch="sal", alignment="random-1").alignment == "random-1"
    p = tmp_path / "c.yaml"
    p.write_text("preset: mini\narch: single\ntasks: [fk/microwave]\n")
    assert make_config(load_config(str(p))).alignment == "unique"


def test_paper_preset_batch_is_1280_per_domain_with_per_domain_updates():
    sac = PRESETS["paper"].sac
    assert sac.batch_size == 1280 and sac.actor_update == "per-domain"
    assert PRESETS["paper-proto"].sac.batch_size == 640  # the prototype's


def test_a_plugin_domain_does_not_change_the_papers_runs(monkeypatch):
    """With a third domain installed, the presets and a run given no tasks still train the
    paper's twenty tasks; the plugin's tasks train when asked for."""
    import toy_domain

    from salctl.envs.registry import DOMAINS, all_task_keys, paper_task_keys
    from salctl.presets import PRESETS, make_config

    before = len(all_task_keys())
    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)
    assert len(all_task_keys()) == before + 3
    assert len(paper_task_keys()) == 20 and {k.split("/")[0] for k in paper_task_keys()} == {"mw", "fk"}
    for name in ("paper", "paper-proto", "mini"):
        cfg = make_config(PRESETS[name])
        assert cfg.tasks == (PRESETS[name].tasks or paper_task_keys())
    asked = make_config(PRESETS["mini"], tasks=("toy/left", "mw/reach-v3"))
    assert asked.tasks == ("toy/left", "mw/reach-v3")
