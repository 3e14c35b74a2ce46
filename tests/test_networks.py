"""Actor architectures, padded layout, multi-head slicing, tanh-Gaussian log-prob, twin Q."""

import math

import pytest
import torch
from learner_specs import FK, MW, NET, NUM_IDS

from salctl.config import NetConfig
from salctl.networks import ARCHS, Actor, DomainSpec, TwinQ, tanh_gaussian_log_prob

MULTI = [a for a in ARCHS if not ARCHS[a].single_domain]


def make(arch, domains=(MW, FK), seed=0):
    return Actor(domains, NUM_IDS, arch, NET, torch.Generator().manual_seed(seed))


def inputs(spec, n=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, spec.obs_dim, generator=g)
    task = torch.arange(n) % spec.n_tasks
    return obs, task


def test_registry_has_the_five_architectures():
    assert set(ARCHS) == {"sal", "pad-heads", "pad-max", "trans-max", "single"}


@pytest.mark.parametrize("arch", MULTI)
def test_shapes_of_every_architecture_for_both_domains(arch):
    actor = make(arch)
    groups = [("mw", *inputs(MW, 7)), ("fk", *inputs(FK, 5))]
    outs, xs, hs = actor.forward_with_latents(groups)
    (m_mw, s_mw), (m_fk, s_fk) = outs
    assert m_mw.shape == s_mw.shape == (7, 4)
    assert m_fk.shape == s_fk.shape == (5, 9)
    trunk_in = 62 + NUM_IDS if ARCHS[arch].padded else NET.latent_dim
    assert xs[0].shape == (7, trunk_in) and xs[1].shape == (5, trunk_in)
    assert hs[0].shape == (7, 10) and hs[1].shape == (5, 10)
    # Running a domain alone gives the same result as inside a union (per-sample network).
    alone = actor([("fk", *inputs(FK, 5))])[0]
    torch.testing.assert_close(alone[0], m_fk)


@pytest.mark.parametrize("spec", [MW, FK])
def test_single_architecture_takes_one_domain(spec):
    actor = make("single", (spec,))
    ((mean, log_std),) = actor([(spec.name, *inputs(spec))])
    assert mean.shape == (7, spec.action_dim)
    with pytest.raises(ValueError, match="exactly one domain"):
        make("single", (MW, FK))


def test_unknown_architecture_and_bad_ids_are_refused():
    with pytest.raises(ValueError, match="unknown architecture"):
        make("nope")
    bad = DomainSpec("mw", 39, 4, 3, ("mw/a",), (NUM_IDS,))
    with pytest.raises(ValueError, match="outside"):
        make("sal", (bad,))


def test_padded_layout_puts_goal_in_last_slots():
    actor = make("pad-heads")
    obs, task = inputs(MW, 6)
    x = actor.encode("mw", obs, task)
    assert x.shape == (6, 62 + NUM_IDS)
    torch.testing.assert_close(x[:, :36], obs[:, :36], rtol=0, atol=0)
    assert torch.count_nonzero(x[:, 36:59]) == 0
    torch.testing.assert_close(x[:, 59:62], obs[:, 36:39], rtol=0, atol=0)
    ids = torch.tensor(MW.task_ids)[task]
    torch.testing.assert_close(x[:, 62:], torch.nn.functional.one_hot(ids, NUM_IDS).float())

    fobs, ftask = inputs(FK, 6)
    fx = actor.encode("fk", fobs, ftask)
    torch.testing.assert_close(fx[:, :62], fobs, rtol=0, atol=0)
    assert fx[:, 62:].argmax(1).tolist() == [FK.task_ids[t] for t in ftask.tolist()]


def test_padded_layout_is_generic_in_the_specs():
    a = DomainSpec("x", 5, 2, 2, ("x/a",), (0,))
    b = DomainSpec("y", 8, 3, 1, ("y/a",), (1,))
    actor = Actor((a, b), 2, "pad-max", NET, torch.Generator().manual_seed(0))
    obs = torch.arange(1.0, 6.0).view(1, 5)
    x = actor.encode("x", obs, torch.tensor([0]))
    assert x.tolist() == [[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 4.0, 5.0, 1.0, 0.0]]


def test_translation_input_carries_the_one_hot():
    actor = make("sal")
    obs, _ = inputs(MW, 3)
    x0 = actor.encode("mw", obs, torch.tensor([0, 0, 0]))
    x1 = actor.encode("mw", obs, torch.tensor([1, 1, 1]))
    assert not torch.allclose(x0, x1)


def perturb(layer, rows):
    with torch.no_grad():
        layer.weight[rows] += 1.0
        layer.bias[rows] += 1.0


@pytest.mark.parametrize("arch", ["sal", "pad-heads"])
def test_domain_head_slice_picks_the_task(arch):
    actor = make(arch)
    obs = inputs(MW, 1)[0].expand(3, -1)
    task = torch.tensor([0, 1, 2])
    before = actor([("mw", obs, task)])[0][0]
    # Task 1's slice of the wide layer: rows [2A, 4A) (mean then log-std).
    perturb(actor.heads["mw"].out, slice(8, 16))
    after = actor([("mw", obs, task)])[0][0]
    torch.testing.assert_close(after[[0, 2]], before[[0, 2]], rtol=0, atol=0)
    assert (after[1] - before[1]).abs().min() > 1e-3


@pytest.mark.parametrize("arch", ["pad-max", "trans-max"])
def test_shared_head_slices_are_global_and_truncated(arch):
    actor = make(arch)
    obs_mw, obs_fk = inputs(MW, 1)[0].expand(3, -1), inputs(FK, 1)[0].expand(3, -1)
    task = torch.tensor([0, 1, 2])
    groups = [("mw", obs_mw, task), ("fk", obs_fk, task)]
    before = actor(groups)
    # fk task 1 is global task 4; its slice is rows [4 * 18, 5 * 18) of the 9-wide head.
    perturb(actor.shared_head.out, slice(4 * 18, 5 * 18))
    after = actor(groups)
    torch.testing.assert_close(after[0][0], before[0][0], rtol=0, atol=0)
    torch.testing.assert_close(after[1][0][[0, 2]], before[1][0][[0, 2]], rtol=0, atol=0)
    assert (after[1][0][1] - before[1][0][1]).abs().min() > 1e-3

    # mw uses the first 4 of the 9 mean and log-std entries of its task's slice.
    h = actor.trunk(actor.encode("mw", obs_mw, task))
    full = actor.shared_head.out(actor.shared_head.body(h)).view(3, 6, 18)
    rows = full[torch.arange(3), task]
    torch.testing.assert_close(after[0][0], rows[:, :4])
    torch.testing.assert_close(after[0][1], rows[:, 9:13].clamp(NET.log_std_min, NET.log_std_max))


def test_log_std_is_clipped():
    net = NetConfig(
        translation_hidden=(4,),
        latent_dim=4,
        trunk_hidden=(4,),
        head_hidden=(),
        log_std_min=-0.5,
        log_std_max=0.25,
    )
    actor = Actor((MW,), NUM_IDS, "sal", net, torch.Generator().manual_seed(0))
    with torch.no_grad():
        actor.heads["mw"].out.bias[4:8] = 50.0
        actor.heads["mw"].out.bias[12:16] = -50.0
    _, log_std = actor([("mw", inputs(MW, 2)[0], torch.tensor([0, 1]))])[0]
    assert log_std[0].tolist() == [0.25] * 4
    assert log_std[1].tolist() == [-0.5] * 4


def test_tanh_gaussian_log_prob_matches_reference():
    g = torch.Generator().manual_seed(1)
    mean = torch.randn(64, 3, generator=g, dtype=torch.float64)
    log_std = torch.randn(64, 3, generator=g, dtype=torch.float64).clamp(-2, 1)
    eps = torch.randn(64, 3, generator=g, dtype=torch.float64)
    u = mean + log_std.exp() * eps
    ours = tanh_gaussian_log_prob(eps, log_std, u)
    base = torch.distributions.Normal(mean, log_std.exp())
    ref = (base.log_prob(u) - torch.log1p(-(torch.tanh(u) ** 2))).sum(-1)
    torch.testing.assert_close(ours, ref, rtol=1e-9, atol=1e-9)


def test_tanh_gaussian_density_integrates_to_one():
    # 1-d numerical check: the density of a = tanh(u) over (-1, 1) integrates to 1.
    a = torch.linspace(-1 + 1e-7, 1 - 1e-7, 400001, dtype=torch.float64)
    u = torch.atanh(a)
    mean, log_std = torch.tensor(0.3, dtype=torch.float64), torch.tensor(-0.2, dtype=torch.float64)
    eps = (u - mean) / log_std.exp()
    dens = tanh_gaussian_log_prob(
        eps.view(-1, 1), log_std.expand(a.shape[0], 1), u.view(-1, 1)
    ).exp()
    assert math.isclose(torch.trapezoid(dens, a).item(), 1.0, rel_tol=1e-4)


def test_sample_uses_the_given_generator():
    mean, log_std = torch.zeros(4, 2), torch.zeros(4, 2)
    a1, lp1 = Actor.sample(mean, log_std, torch.Generator().manual_seed(5))
    a2, lp2 = Actor.sample(mean, log_std, torch.Generator().manual_seed(5))
    a3, _ = Actor.sample(mean, log_std, torch.Generator().manual_seed(6))
    assert torch.equal(a1, a2) and torch.equal(lp1, lp2)
    assert not torch.equal(a1, a3)
    assert a1.abs().max() < 1


def test_twin_q_matches_two_separate_networks_and_slices_by_task():
    q = TwinQ(6, (5, 4), n_tasks=3, gen=torch.Generator().manual_seed(0))
    x = torch.randn(9, 6, generator=torch.Generator().manual_seed(1))
    task = torch.arange(9) % 3
    out = q(x, task)
    assert out.shape == (2, 9)
    for k in range(2):
        h = x
        for i, (w, b) in enumerate(zip(q.weights, q.biases, strict=True)):
            h = h @ w[k] + b[k, 0]
            if i < len(q.weights) - 1:
                h = h.relu()
        torch.testing.assert_close(out[k], h[torch.arange(9), task])
    assert not torch.allclose(out[0], out[1])  # two independently initialised networks


def test_initialisation_is_seeded():
    a, b, c = make("sal", seed=0), make("sal", seed=0), make("sal", seed=1)
    pa, pb, pc = (torch.cat([p.flatten() for p in m.parameters()]) for m in (a, b, c))
    assert torch.equal(pa, pb)
    assert not torch.equal(pa, pc)
    # PyTorch's default Linear initialisation bound, 1 / sqrt(fan_in).
    first = a.translation["mw"][0]
    bound = 1 / math.sqrt(MW.obs_dim + NUM_IDS)
    assert first.weight.abs().max() <= bound
    assert first.weight.abs().max() > 0.9 * bound


def test_pad_hidden_makes_a_padded_actor_as_deep_as_sal():
    import dataclasses

    import torch
    from learner_specs import FK, MW, NET, NUM_IDS

    def depth(arch, net):
        actor = Actor((MW, FK), NUM_IDS, arch, net, torch.Generator().manual_seed(0))
        trunk_in = 0 if actor.translation is None else len(
            [m for m in actor.translation["mw"] if isinstance(m, torch.nn.Linear)])
        trunk = len([m for m in actor.trunk if isinstance(m, torch.nn.Linear)])
        return trunk_in + trunk

    assert depth("pad-heads", NET) == depth("sal", NET) - len(NET.translation_hidden)
    deep = dataclasses.replace(NET, pad_hidden=NET.translation_hidden)
    assert depth("pad-heads", deep) == depth("sal", NET)


# Two sizes of every layer kind: the shared tiny one, and one with the optional layers swapped
# (a padded actor's own layers, no trunk or head hidden layers, a deeper critic).
COUNTED_NETS = [NET, NetConfig(translation_hidden=(), latent_dim=7, trunk_hidden=(),
                               pad_hidden=(11, 6), head_hidden=(), critic_hidden=(5, 9, 3))]


@pytest.mark.parametrize("net", COUNTED_NETS, ids=["tiny", "other-layers"])
@pytest.mark.parametrize("arch", list(ARCHS))
def test_computed_sizes_are_the_built_networks(arch, net):
    """`salctl.sizes` counts what the networks hold, part by part, tensor by tensor (the dry
    run counts from it and builds nothing)."""
    from salctl import sizes

    for domains in ([(MW,), (FK,)] if ARCHS[arch].single_domain else [(MW, FK), (FK,)]):
        actor = Actor(domains, NUM_IDS, arch, net, torch.Generator().manual_seed(0))
        parts = sizes.actor_tensors(domains, NUM_IDS, arch, net)
        built = {f"translation/{k}": m for k, m in (actor.translation or {}).items()}
        built["trunk"] = actor.trunk
        built.update({f"head/{k}": m for k, m in (actor.heads or {}).items()})
        if actor.shared_head is not None:
            built["head"] = actor.shared_head
        assert parts == {k: [p.numel() for p in m.parameters()] for k, m in built.items()}
        assert sizes.actor_parameters(domains, NUM_IDS, arch, net) == sum(
            p.numel() for p in actor.parameters())
        critics = [TwinQ(d.obs_dim + NUM_IDS + d.action_dim, net.critic_hidden, d.n_tasks,
                         torch.Generator().manual_seed(0)) for d in domains]
        assert sizes.critic_tensors(domains, NUM_IDS, net) == [
            p.numel() for q in critics for p in q.parameters()]
        assert sizes.critic_parameters(domains, NUM_IDS, net) == sum(
            p.numel() for q in critics for p in q.parameters())


@pytest.mark.parametrize("preset", ["mini", "paper"])
@pytest.mark.parametrize("arch", list(ARCHS))
def test_computed_sizes_are_the_learners_at_the_presets(arch, preset):
    """The same at the presets' widths, on the run's own domains and alignment, against the
    learner a run builds."""
    from salctl import sizes
    from salctl.plan import plan_run
    from salctl.presets import PRESETS, make_config
    from salctl.sac import MultiTaskSAC

    tasks = ("mw/reach-v3", "mw/push-v3") if arch == "single" else None
    plan = plan_run(make_config(PRESETS[preset], tasks=tasks, arch=arch), "cpu")
    cfg = plan.config
    learner = MultiTaskSAC(plan.domains, plan.num_ids, arch, cfg.net, cfg.sac, "cpu", 0)
    assert sizes.actor_parameters(plan.domains, plan.num_ids, arch, cfg.net) == sum(
        p.numel() for p in learner.actor.parameters())
    assert sizes.critic_parameters(plan.domains, plan.num_ids, cfg.net) == sum(
        p.numel() for p in learner.critics.parameters())
