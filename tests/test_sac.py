"""Multi-task SAC: what an update moves, temperatures, Polyak targets, exact resume, seeding."""

import copy
import dataclasses

import numpy as np
import pytest
import torch
from learner_specs import FK, MW, NET, NUM_IDS

from salctl.buffers import Batch
from salctl.config import SACConfig
from salctl.sac import MultiTaskSAC

SAC = SACConfig(actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-2)


def learner(arch="sal", domains=(MW, FK), seed=0, sac=SAC, device="cpu"):
    return MultiTaskSAC(domains, NUM_IDS, arch, NET, sac, device, seed)


def batch(spec, counts, seed=0):
    rng = np.random.default_rng(seed)
    n = int(sum(counts))
    return Batch(
        obs=rng.standard_normal((n, spec.obs_dim)).astype(np.float32),
        action=rng.uniform(-1, 1, (n, spec.action_dim)).astype(np.float32),
        reward=rng.standard_normal(n).astype(np.float32),
        next_obs=rng.standard_normal((n, spec.obs_dim)).astype(np.float32),
        terminated=(rng.random(n) < 0.2).astype(np.float32),
        task_idx=np.repeat(np.arange(spec.n_tasks), counts),
    )


def both(seed=0):
    return {"mw": batch(MW, [4, 4, 4], seed), "fk": batch(FK, [3, 3, 3], seed + 1)}


def snapshot(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


def test_act_shapes_range_and_determinism():
    agent = learner()
    obs = np.random.default_rng(0).standard_normal((6, 62)).astype(np.float32)
    task = np.array([0, 1, 2, 0, 1, 2])
    a = agent.act("fk", obs, task, deterministic=False)
    assert a.shape == (6, 9) and a.dtype == np.float32
    assert np.abs(a).max() <= 1.0
    d1 = agent.act("fk", obs, task, deterministic=True)
    d2 = agent.act("fk", obs, task, deterministic=True)
    np.testing.assert_array_equal(d1, d2)
    with torch.no_grad():
        ((mean, _),) = agent.actor([("fk", torch.from_numpy(obs), torch.from_numpy(task))])
    np.testing.assert_allclose(d1, torch.tanh(mean).numpy(), rtol=0, atol=0)
    assert not np.array_equal(a, agent.act("fk", obs, task, deterministic=False))
    with pytest.raises(ValueError, match="task indices"):
        agent.act("fk", obs, np.array([0, 1, 2, 3, 0, 0]), deterministic=True)
    with pytest.raises(ValueError, match="unknown domain"):
        agent.act("xx", obs, task, deterministic=True)


@pytest.mark.parametrize("arch", ["sal", "pad-heads", "pad-max", "trans-max"])
def test_every_architecture_updates_and_reports_finite_stats(arch):
    agent = learner(arch)
    stats = agent.update(both())
    assert set(stats) == {"critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q"}
    assert all(np.isfinite(v) for v in stats.values())
    lat = agent.latents("mw", batch(MW, [2, 2, 2]).obs, np.array([0, 0, 1, 1, 2, 2]))
    width = 62 + NUM_IDS if arch.startswith("pad") else NET.latent_dim
    assert lat["translation"].shape == (6, width) and lat["trunk"].shape == (6, 10)


def test_single_architecture_needs_one_domain():
    agent = learner("single", (MW,))
    agent.update({"mw": batch(MW, [2, 2, 2])})
    with pytest.raises(ValueError, match="exactly one domain"):
        learner("single", (MW, FK))


@pytest.mark.parametrize("only", ["mw", "fk"])
def test_sal_trunk_moves_from_each_domain_alone(only):
    agent = learner()
    trunk = snapshot(agent.actor.trunk)
    agent.update({only: both()[only]})
    assert not same(trunk, snapshot(agent.actor.trunk))


@pytest.mark.parametrize("absent", ["missing", "zero rows"])
def test_domain_without_rows_is_left_exactly_alone(absent):
    agent = learner()
    # A joint step first, so Adam has momentum for fk's parameters that could move them.
    agent.update(both(0))
    fk_parts = {
        "translation": agent.actor.translation["fk"],
        "head": agent.actor.heads["fk"],
        "critic": agent.critics["fk"],
        "target": agent.critic_targets["fk"],
    }
    before = {k: snapshot(m) for k, m in fk_parts.items()}
    alpha_before = agent.alphas()
    mw_head = snapshot(agent.actor.heads["mw"])

    b = both(1)
    if absent == "zero rows":
        b["fk"] = batch(FK, [0, 0, 0])
    else:
        del b["fk"]
    agent.update(b)

    for k, m in fk_parts.items():
        assert same(before[k], snapshot(m)), k
    for p in [
        *agent.actor.translation["fk"].parameters(),
        *agent.actor.heads["fk"].parameters(),
        *agent.critics["fk"].parameters(),
    ]:
        assert p.grad is None
    alphas = agent.alphas()
    np.testing.assert_array_equal(alphas[3:], alpha_before[3:])
    assert (alphas[:3] != alpha_before[:3]).all()
    assert not same(mw_head, snapshot(agent.actor.heads["mw"]))


def test_task_without_rows_keeps_its_temperature():
    agent = learner()
    agent.update(both(0))
    before = agent.alphas()
    agent.update({"mw": batch(MW, [4, 0, 4]), "fk": batch(FK, [3, 3, 3])})
    after = agent.alphas()
    assert after[1] == before[1]
    assert after[0] != before[0] and after[2] != before[2]


@pytest.mark.parametrize(("scale", "direction"), [(-5.0, 1.0), (5.0, -1.0)])
def test_alpha_moves_toward_target_entropy(scale, direction):
    # scale -5: target entropy +5|A| is above any reachable entropy, so alpha must grow;
    # scale +5: target -5|A| is far below the policy's entropy, so alpha must shrink.
    agent = learner(sac=dataclasses.replace(SAC, target_entropy_scale=scale))
    before = agent.alphas()
    agent.update(both())
    assert (np.sign(agent.alphas() - before) == direction).all()


def test_polyak_update_is_exact():
    agent = learner()
    agent.update(both(0))
    targ_before = snapshot(agent.critic_targets)
    agent.update(both(1))
    online = snapshot(agent.critics)
    tau = SAC.tau
    for k, old in targ_before.items():
        expected = old.mul(1 - tau).add(online[k], alpha=tau)
        assert torch.equal(agent.critic_targets.state_dict()[k], expected), k
    assert not same(targ_before, snapshot(agent.critic_targets))


def test_targets_start_equal_to_online_critics():
    agent = learner()
    assert same(snapshot(agent.critics), snapshot(agent.critic_targets))
    assert all(not p.requires_grad for p in agent.critic_targets.parameters())


@pytest.mark.parametrize("mode", ["joint", "per-domain"])
def test_loss_is_the_mean_over_the_union(mode):
    # gamma = 0 makes the critic target the reward alone, so the three learners' losses are
    # comparable: the union's loss (joint) or the reported loss (per-domain: each domain's own
    # mean, then weighted by rows) is the row-weighted mean of the domains' losses.
    sac = dataclasses.replace(SAC, gamma=0.0, actor_update=mode)
    b = {"mw": batch(MW, [6, 6, 6]), "fk": batch(FK, [1, 1, 0])}
    joint = learner(sac=sac).update(b)["critic_loss"]
    mw = learner(sac=sac).update({"mw": b["mw"]})["critic_loss"]
    fk = learner(sac=sac).update({"fk": b["fk"]})["critic_loss"]
    assert mw != fk
    assert joint == pytest.approx((18 * mw + 2 * fk) / 20, rel=1e-5)


@pytest.mark.slow
def test_critic_learns_a_fixed_target():
    sac = dataclasses.replace(SAC, gamma=0.0)
    agent = learner(sac=sac)
    b = both()
    first = agent.update(b)["critic_loss"]
    for _ in range(150):
        last = agent.update(b)["critic_loss"]
    assert last < 0.5 * first


def test_state_dict_round_trip_is_an_exact_resume():
    a = learner(seed=0)
    for s in range(3):
        a.update(both(s))
        a.act("mw", batch(MW, [1, 1, 1]).obs, np.arange(3), deterministic=False)
    state = copy.deepcopy(a.state_dict())
    b = learner(seed=7)
    b.load_state_dict(state)
    assert b.updates == a.updates == 3
    np.testing.assert_array_equal(b.samples, a.samples)
    assert a.samples.tolist() == [12, 12, 12, 9, 9, 9]

    obs = batch(FK, [2, 2, 2]).obs
    np.testing.assert_array_equal(
        a.act("fk", obs, np.arange(6) % 3, False), b.act("fk", obs, np.arange(6) % 3, False)
    )
    for s in range(3, 5):
        assert a.update(both(s)) == b.update(both(s))
    assert same(snapshot(a.actor), snapshot(b.actor))
    assert same(snapshot(a.critic_targets), snapshot(b.critic_targets))
    np.testing.assert_array_equal(a.alphas(), b.alphas())


def test_state_of_another_setup_is_refused():
    state = learner().state_dict()
    with pytest.raises(ValueError, match="arch"):
        learner("pad-heads").load_state_dict(state)


def test_same_seed_same_results_other_seed_differs():
    runs = []
    for seed in (0, 0, 1):
        agent = learner(seed=seed)
        stats = [agent.update(both(s)) for s in range(3)]
        act = agent.act("mw", batch(MW, [1, 1, 1]).obs, np.arange(3), deterministic=False)
        runs.append((stats, act))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][0] != runs[2][0]
    assert not np.array_equal(runs[0][1], runs[2][1])


def test_update_without_samples_is_refused():
    with pytest.raises(ValueError, match="at least one sample"):
        learner().update({"mw": batch(MW, [0, 0, 0])})


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_runs_on_cuda():
    agent = learner(device="cuda")
    stats = agent.update(both())
    assert all(np.isfinite(v) for v in stats.values())
    a = agent.act("mw", batch(MW, [1, 1, 1]).obs, np.arange(3), deterministic=False)
    assert a.shape == (3, 4) and a.dtype == np.float32
    lat = agent.latents("fk", batch(FK, [1, 1, 1]).obs, np.arange(3))
    assert lat["trunk"].shape == (3, 10)
    state = copy.deepcopy(agent.state_dict())
    other = learner(device="cuda", seed=3)
    other.load_state_dict(state)
    assert agent.update(both(1)) == other.update(both(1))


def test_per_domain_update_is_each_domain_in_turn_on_its_own_batch():
    """Section 3.3: each domain's optimizer steps its translation layer, head and the shared
    trunk on its own batch, Meta-World first: one update of both equals an update of
    Meta-World alone followed by one of the kitchen alone."""
    b = both(5)
    a = learner()
    a.update(b)
    c = learner()
    c.update({"mw": b["mw"]})
    c.update({"fk": b["fk"]})
    assert same(snapshot(a.actor), snapshot(c.actor))
    assert same(snapshot(a.critics), snapshot(c.critics))
    assert same(snapshot(a.critic_targets), snapshot(c.critic_targets))
    np.testing.assert_array_equal(a.alphas(), c.alphas())
    # The joint mode is a different step (one optimizer on the union).
    j = learner(sac=dataclasses.replace(SAC, actor_update="joint"))
    j.update(b)
    assert not same(snapshot(a.actor), snapshot(j.actor))


def test_per_domain_optimizers_hold_their_domains_parameters_and_the_trunk():
    agent = learner()
    assert set(agent.actor_opts) == {"mw", "fk"}
    trunk = {id(p) for p in agent.actor.trunk.parameters()}
    for name, other in (("mw", "fk"), ("fk", "mw")):
        held = {id(p) for g in agent.actor_opts[name].param_groups for p in g["params"]}
        assert trunk <= held
        assert {id(p) for p in agent.actor.translation[name].parameters()} <= held
        assert {id(p) for p in agent.actor.heads[name].parameters()} <= held
        assert not held & {id(p) for p in agent.actor.translation[other].parameters()}
        assert not held & {id(p) for p in agent.actor.heads[other].parameters()}
    joint = learner(sac=dataclasses.replace(SAC, actor_update="joint"))
    assert set(joint.actor_opts) == {"joint"}


@pytest.mark.parametrize("mode", ["joint", "per-domain"])
def test_temperatures_are_not_clipped_with_the_networks(mode):
    # A vanishing clip norm stops the networks (Adam's step of a 1e-12 gradient is ~1e-4 of
    # its rate) but not the temperatures, which take a full Adam step of alpha_lr.
    sac = dataclasses.replace(SAC, grad_clip=1e-12, actor_update=mode)
    agent = learner(sac=sac)
    before_alpha = agent.alphas()
    before_actor = snapshot(agent.actor)
    agent.update(both())
    moved = np.abs(np.log(agent.alphas()) - np.log(before_alpha))
    assert np.all(moved > 0.5 * SAC.alpha_lr)
    drift = max(float((before_actor[k] - v).abs().max()) for k, v in snapshot(agent.actor).items())
    assert drift < 1e-5


def test_unknown_actor_update_is_refused():
    with pytest.raises(ValueError, match="valid: per-domain, joint"):
        learner(sac=dataclasses.replace(SAC, actor_update="both"))


def test_a_generator_state_of_another_kind_of_device_is_refused_in_one_line(tmp_path):
    """A CUDA generator's state is 16 bytes, a CPU one's 5056: a checkpoint of a GPU learner
    cannot resume on the CPU (or the reverse) and says so, naming --device."""
    agent = learner()
    state = agent.state_dict()
    state["act_rng"] = torch.zeros(16, dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"act_rng generator is of a learner on another kind of "
                                         r"device \(16-byte state; this cpu learner's is 5056\)"):
        learner().load_state_dict(state)
    # A state moved off the CPU by torch.load's map_location is taken back to it.
    moved = agent.state_dict()
    moved["update_rng"] = moved["update_rng"].clone()
    other = learner(seed=3)
    other.load_state_dict(moved)
    assert torch.equal(other._update_gen.get_state(), agent._update_gen.get_state())


def test_the_critic_target_is_the_soft_bellman_backup_computed_by_hand():
    """y = r + gamma (1 - terminated) (min_j Q_targ_j(s', a') - alpha_task log pi(a'|s')),
    loss = sum over both critics and the rows of (Q_j(s, a) - y)^2 / rows, checked row by row
    in float64 with gamma 0.9, terminated 0 and 1, distinct temperatures per task and the
    target critics moved away from the online ones."""
    import math

    from salctl.sac import _TENSORS

    agent = learner(sac=dataclasses.replace(SAC, gamma=0.9))
    with torch.no_grad():  # targets different from the online critics, as after updates
        for p in agent.critic_targets.parameters():
            p.add_(0.05 * torch.randn_like(p))
    b = batch(MW, [2, 2, 2], seed=3)
    b = dataclasses.replace(b, terminated=np.array([0, 1, 0, 1, 1, 0], np.float32))
    groups = agent._groups({"mw": b})
    gs = [{k: g[k] for k in _TENSORS} for g in groups]
    eps = [torch.randn(6, MW.action_dim, generator=torch.Generator().manual_seed(1))]
    alpha = torch.tensor([0.5, 0.25, 2.0, 1.5, 0.75, 1.0, 3.0, 0.1, 0.2, 0.3])[:NUM_IDS]
    loss, _ = agent._critic_loss(("mw",), gs, eps, alpha)

    g = gs[0]
    total = 0.0
    with torch.no_grad():
        for i in range(6):
            task = g["task"][i:i + 1]
            (mean, log_std), = agent.actor([("mw", g["nobs"][i:i + 1], task)])
            e = eps[0][i:i + 1].double()
            mean, log_std = mean.double(), log_std.double()
            u = mean + log_std.exp() * e
            a2 = torch.tanh(u)
            # log N(u; mean, std) - sum log(1 - tanh(u)^2): the tanh-Gaussian density.
            logp = float((-0.5 * e.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum()
                         - torch.log(1 - a2.pow(2) + 1e-12).sum())
            q_next = agent.critic_targets["mw"](torch.cat([g["nx"][i:i + 1], a2.float()], 1), task)
            soft = float(q_next.min()) - float(alpha[g["gidx"][i]]) * logp
            y = float(g["rew"][i]) + 0.9 * (1 - float(g["term"][i])) * soft
            q = agent.critics["mw"](torch.cat([g["x"][i:i + 1], g["act"][i:i + 1]], 1), task)
            total += sum((float(qj) - y) ** 2 for qj in q.reshape(-1))
    assert loss.item() == pytest.approx(total / 6, rel=1e-4)
    # The terminated rows' targets are the reward alone: with gamma 0 only they keep their loss.
    zero = learner(sac=dataclasses.replace(SAC, gamma=0.0))
    zero.critics.load_state_dict(agent.critics.state_dict())
    assert zero._critic_loss(("mw",), gs, eps, alpha)[0].item() != pytest.approx(loss.item())
