"""Named configurations (``--config mini|cpu|paper``) and YAML configuration files.

Each preset value says where it comes from: the paper (section), the paper's public prototype or
standard MT10 practice (Meta-World+, mtrl); docs/protocol.md lists the paper preset value by
value with its source. A YAML file starts from ``preset:`` (default ``mini``) and overrides fields by name::

    preset: cpu
    arch: sal
    train: {epochs: 5, eval_episodes: 3}
    net: {trunk_hidden: [256, 256]}
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from salctl import yamlio
from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
from salctl.envs.registry import paper_task_keys
from salctl.errors import SalctlError

PRESETS: dict[str, RunConfig] = {
    # Seconds on a CPU: tiny networks, two short epochs of every task. For CI and smoke tests.
    "mini": RunConfig(
        preset="mini",
        net=NetConfig(
            translation_hidden=(32,), latent_dim=32, trunk_hidden=(32, 32),
            head_hidden=(32,), critic_hidden=(32, 32),
        ),
        sac=SACConfig(batch_size=32),
        train=TrainConfig(
            epochs=2, steps_per_epoch=20, warmup_steps=10, buffer_capacity=1000,
            eval_episodes=1, max_episode_steps=20, latent_states=8,
        ),
    ),
    # A learning check that fits about 20 minutes of a 2-core CPU (docs/protocol.md): SB3-sized
    # networks (2 x 256 like stable-baselines3's default), batch 256 per gradient step, and the
    # two tasks a CPU can learn something on in that time; 128 per domain (256 per gradient step).
    "cpu": RunConfig(
        preset="cpu",
        tasks=("mw/reach-v3", "fk/slide-cabinet"),
        net=NetConfig(
            translation_hidden=(256,), latent_dim=256, trunk_hidden=(256,),
            head_hidden=(256,), critic_hidden=(256, 256),
        ),
        sac=SACConfig(batch_size=128, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4),
        train=TrainConfig(
            epochs=12, steps_per_epoch=3000, warmup_steps=1000, buffer_capacity=100_000,
            eval_episodes=5, max_episode_steps=200, latent_states=64,
        ),
    ),
    # The paper's scale; every value and its source is listed in docs/protocol.md. Networks:
    # the prototype's (translation 400-400-400, trunk 6 x 400, heads 400-400 + per-task slice,
    # critics 3 x 400). SAC: 1280 transitions per domain per gradient step (128 per task, the
    # standard MT10 batch) and per-domain actor optimizers (paper 3.3, prototype). Schedule
    # (paper appendix D): an evaluation of 100 episodes per task every 50,000 gradient steps,
    # 40 of them (2M env steps per task). 50,000 x 128 = 6.4M samples of a task per epoch: the
    # paper's Tables 4 and 5 are 3-seed means of such epochs (docs/protocol.md, "The paper's
    # grid"), and 40 epochs reach every value they print.
    "paper": RunConfig(
        preset="paper",
        net=NetConfig(),
        sac=SACConfig(batch_size=1280, actor_update="per-domain"),
        train=TrainConfig(
            epochs=40, steps_per_epoch=50_000, warmup_steps=1000, buffer_capacity=1_000_000,
            eval_episodes=100, eval_goals="cycle", latent_states=256,
            evaluator="parallel",
        ),
    ),
    # The prototype's cadence and batch: 50 episodes per task every 10,000 vector steps (200
    # evaluations over the same 2M env steps per task), 640 transitions per domain.
    "paper-proto": RunConfig(
        preset="paper-proto",
        net=NetConfig(),
        sac=SACConfig(batch_size=640, actor_update="per-domain"),
        train=TrainConfig(
            epochs=200, steps_per_epoch=10_000, warmup_steps=1000, buffer_capacity=1_000_000,
            eval_episodes=50, eval_goals="cycle", latent_states=256,
            evaluator="parallel",
        ),
    ),
}

_SECTIONS = {"net": NetConfig, "sac": SACConfig, "train": TrainConfig}
_TOP = {f.name for f in dataclasses.fields(RunConfig)} - set(_SECTIONS) - {"preset"}


def _check_value(default: Any, value: Any) -> Any:
    """``value`` converted to the type of ``default``, or None when it does not fit."""
    if isinstance(default, tuple):
        ok = isinstance(value, list | tuple) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        )
        return tuple(value) if ok else None
    if isinstance(default, bool):
        return value if isinstance(value, bool) else None
    if isinstance(value, bool):
        return None
    if isinstance(default, float):
        return float(value) if isinstance(value, int | float) else None
    return value if isinstance(value, type(default)) else None


def _coerce(cls: type, section: str, values: dict, source: str) -> dict:
    defaults = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    out = {}
    for key, value in values.items():
        if key not in names:
            raise SalctlError(
                f"{source}: unknown key {section}.{key}; valid: {', '.join(sorted(names))}"
            )
        default = getattr(defaults, key)
        checked = _check_value(default, value)
        if checked is None:
            kind = "list of integers" if isinstance(default, tuple) else type(default).__name__
            hint = ""
            if isinstance(default, str) and isinstance(value, bool):
                # YAML 1.1 reads on/off/yes/no unquoted as booleans.
                hint = " (YAML reads on, off, yes and no as booleans: quote the word)"
            raise SalctlError(f"{source}: {section}.{key} must be a {kind}, got {value!r}{hint}")
        out[key] = checked
    return out


def _reward_versions(base: dict[str, str], value: Any, source: str) -> dict[str, str]:
    """``base`` with the domains named in ``value`` (``{fk: "1"}``) set to those versions."""
    from salctl.envs.registry import get_domain

    if not isinstance(value, dict):
        raise SalctlError(f"{source}: reward_versions must be a mapping of domain to version, "
                          f"e.g. {{fk: '2'}}")
    out = dict(base)
    for name, version in value.items():
        try:
            domain = get_domain(str(name))
        except SalctlError as e:
            raise SalctlError(f"{source}: reward_versions: {e}") from None
        try:
            out[domain.name] = domain.check_reward_version(str(version))
        except SalctlError as e:
            raise SalctlError(f"{source}: {e}") from None
    return out


def apply_overrides(base: RunConfig, data: dict[str, Any], source: str) -> RunConfig:
    """``base`` with the fields named in ``data`` replaced; unknown or mistyped keys refused."""
    top: dict[str, Any] = {}
    for key, value in data.items():
        if key in _SECTIONS:
            if not isinstance(value, dict):
                raise SalctlError(f"{source}: {key} must be a mapping")
            cls = _SECTIONS[key]
            top[key] = dataclasses.replace(getattr(base, key), **_coerce(cls, key, value, source))
        elif key in _TOP:
            if key == "tasks":
                value = tuple(value) if isinstance(value, list | tuple) else value
            if key == "reward_versions":
                value = _reward_versions(base.reward_versions, value, source)
            top[key] = value
        elif key != "preset":
            raise SalctlError(
                f"{source}: unknown key {key!r}; valid: preset, {', '.join(sorted(_TOP | set(_SECTIONS)))}"
            )
    return dataclasses.replace(base, **top)


def load_config(name_or_path: str) -> RunConfig:
    """A preset by name, or a YAML file that starts from ``preset:`` and overrides fields."""
    if name_or_path in PRESETS:
        return PRESETS[name_or_path]
    path = Path(name_or_path)
    if not path.exists():
        raise SalctlError(
            f"unknown config {name_or_path!r}; presets: {', '.join(PRESETS)} (or a YAML path)"
        )
    try:
        data = yamlio.safe_load(path.read_text(), str(path)) or {}
    except yaml.YAMLError as e:
        raise SalctlError(f"{path}: YAML syntax error: {getattr(e, 'problem', e)}") from None
    return config_from_mapping(data, str(path))


def config_from_mapping(data: Any, source: str) -> RunConfig:
    """A configuration written as a mapping (a YAML file's, or a sweep spec's inline
    ``config:``): ``preset:`` (default ``mini``) and the fields it overrides."""
    if not isinstance(data, dict):
        raise SalctlError(f"{source}: expected a mapping of config fields")
    preset = data.get("preset", "mini")
    if preset not in PRESETS:
        raise SalctlError(f"{source}: unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
    return apply_overrides(PRESETS[preset], data, source)


def make_config(base: RunConfig, **overrides) -> RunConfig:
    """``base`` with CLI overrides (None means keep); tasks default to the preset's, else the
    paper's twenty (a plugin domain's tasks only when asked for)."""
    changes = {k: v for k, v in overrides.items() if v is not None and k != "epochs"}
    cfg = dataclasses.replace(base, **changes)
    if overrides.get("epochs") is not None:
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, epochs=overrides["epochs"]))
    if not cfg.tasks:
        cfg = dataclasses.replace(cfg, tasks=paper_task_keys())
    return cfg.with_defaults()
