"""Compiled updates (``SACConfig.compile``): the same results as the eager learner to float
tolerance, the same random draws, the same resumable state; unknown settings refused."""

import copy
import dataclasses

import numpy as np
import pytest
import torch
from learner_specs import FK, MW, NET, NUM_IDS
from test_sac import SAC, batch, both

from salctl.db import ResultsDB
from salctl.sac import MultiTaskSAC, compile_mode

# torch.compile's own tracing calls a deprecated torch.jit API: that warning only.
pytestmark = pytest.mark.filterwarnings(
    "ignore:`torch.jit.script_method` is deprecated:DeprecationWarning"
)

RTOL, ATOL = 1e-4, 1e-6
"""Losses and parameters: within 1e-4 relative (1e-6 absolute for values near zero)."""


def _cxx_missing() -> str:
    """Why inductor cannot compile CPU kernels here (it needs a C++ compiler), or ''."""
    try:
        from torch._inductor.cpp_builder import get_cpp_compiler

        get_cpp_compiler()
    except Exception as e:  # the search raises when no compiler is found
        return f"torch.compile on the CPU needs a C++ compiler (g++; CXX): {e}"
    return ""


needs_cxx = pytest.mark.skipif(bool(_cxx_missing()), reason=_cxx_missing() or "-")


def learner(mode, compile, seed=0):
    sac = dataclasses.replace(SAC, actor_update=mode, compile=compile)
    return MultiTaskSAC((MW, FK), NUM_IDS, "sal", NET, sac, "cpu", seed)


def tensors(agent):
    """Every learned tensor of ``agent`` by name."""
    out = {}
    for part in ("actor", "critics", "critic_targets", "log_alpha"):
        out.update({f"{part}.{k}": v for k, v in getattr(agent, part).state_dict().items()})
    return out


def structure(x):
    """The keys, types and tensor shapes of a state dict, values left out."""
    if isinstance(x, dict):
        return {k: structure(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [structure(v) for v in x]
    if isinstance(x, torch.Tensor):
        return ("tensor", tuple(x.shape), x.dtype)
    return type(x).__name__


@needs_cxx
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["per-domain", "joint"])
def test_compiled_learner_matches_eager(mode):
    eager, comp = learner(mode, "off"), learner(mode, "on")
    assert comp.compiled and not eager.compiled
    obs = batch(MW, [1, 1, 1]).obs
    for s in range(4):
        se, sc = eager.update(both(s)), comp.update(both(s))
        assert sc == pytest.approx(se, rel=RTOL, abs=ATOL), s
        for det in (False, True):
            np.testing.assert_allclose(
                comp.act("mw", obs, np.arange(3), det), eager.act("mw", obs, np.arange(3), det),
                rtol=RTOL, atol=ATOL,
            )
    # The noise was drawn outside the compiled code: the generators are where eager left them.
    assert torch.equal(comp._update_gen.get_state(), eager._update_gen.get_state())
    assert torch.equal(comp._act_gen.get_state(), eager._act_gen.get_state())
    te, tc, start = tensors(eager), tensors(comp), tensors(learner(mode, "off"))
    for k in te:
        assert not torch.equal(te[k], start[k]), k  # every tensor moved: the check has teeth
        torch.testing.assert_close(tc[k], te[k], rtol=RTOL, atol=ATOL, msg=k)
    assert comp.samples.tolist() == eager.samples.tolist() and comp.updates == eager.updates

    # Exact resume: the same state in content as an eager learner's; a compiled learner resumed
    # from it continues bit for bit, an eager one to float tolerance.
    state = copy.deepcopy(comp.state_dict())
    assert structure(state) == structure(eager.state_dict())
    again, other = learner(mode, "on", seed=5), learner(mode, "off", seed=5)
    again.load_state_dict(state)
    other.load_state_dict(copy.deepcopy(state))
    s_comp, s_again, s_other = comp.update(both(9)), again.update(both(9)), other.update(both(9))
    assert s_again == s_comp
    assert s_other == pytest.approx(s_comp, rel=RTOL, abs=ATOL)
    assert all(torch.equal(v, tensors(again)[k]) for k, v in tensors(comp).items())


def test_compile_settings():
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert compile_mode("auto", cpu) is None and compile_mode("off", cuda) is None
    assert compile_mode("auto", cuda) == "max-autotune-no-cudagraphs"
    assert compile_mode("on", cpu) == "default"
    assert not learner("per-domain", "auto").compiled  # the CPU: eager unless asked
    with pytest.raises(ValueError, match="valid: auto, on, off"):
        learner("per-domain", "fast")


def test_unknown_compile_setting_fails_before_any_row(cli, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("preset: mini\nsac: {compile: fast}\n")
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", str(cfg), "--db", db)
    assert res.code == 2
    assert "unknown sac.compile 'fast'; valid: auto, on, off" in res.err
    with ResultsDB(db) as store:
        assert store.list_runs() == []
