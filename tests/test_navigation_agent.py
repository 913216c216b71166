"""The navigation agent's parts against hand computations: Double-DQN targets, the option
discount (the paper's gamma per option, or gamma^M), the current-node mask, the rewards and
termination rules of Section 5.4.1 (time-outs as failures), the option transitions."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.transforms import Transform

from navhrl.envs import World
from navhrl.modules.local_code import LocalCode
from navhrl.modules.place_filter import PlaceFilter
from navhrl.modules.qnets import H_DQN, L_DQN, FlatDQN, Standardize
from navhrl.stages.navigate import make_trainer
from navhrl.trainers.agent_step import low_transitions
from navhrl.trainers.evaluation import distinct_starts
from navhrl.trainers.learner import DoubleDQN
from navhrl.trainers.navigation import NavigationTrainer
from navhrl.trainers.options import OptionTracker, Rewards, extrinsic_reward, intrinsic_reward
from navhrl.transforms import PlaceFilterTransform
from tests.nav_worlds import (
    CORRIDOR,
    RECIPE_RULES,
    build_trainer,
    coordinate_cache,
    env_factory,
    small_agent,
)

GAMMA = 0.9


def _learner(n_actions: int = 4, seed: int = 0) -> tuple[DoubleDQN, H_DQN]:
    torch.manual_seed(seed)
    net = H_DQN(3, n_actions, hidden=(8,))
    learner = DoubleDQN(
        net, ["place_cells"], n_actions, lr=1e-3, gamma=GAMMA, buffer_size=64, batch_size=4
    )
    with torch.no_grad():  # a target network that differs from the online one
        for p in learner.loss.target_value_network_params.values(True, True):
            p.add_(0.5 * torch.randn_like(p))
    return learner, net


def _batch(n: int, steps: torch.Tensor | None = None, seed: int = 1) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    td = TensorDict(
        place_cells=torch.randn(n, 3, generator=g),
        action=torch.randint(4, (n,), generator=g),
        next=TensorDict(
            place_cells=torch.randn(n, 3, generator=g),
            reward=torch.randn(n, 1, generator=g),
            terminated=torch.tensor([[i % 3 == 2] for i in range(n)]),
            done=torch.tensor([[i % 3 == 2] for i in range(n)]),
            batch_size=[n],
        ),
        batch_size=[n],
    )
    if steps is not None:
        td["steps_to_next_obs"] = steps.reshape(n, 1)
    return td


def _hand_targets(learner: DoubleDQN, net: H_DQN, td: TensorDict, double: bool = True):
    """``Q(s, a)`` and ``y = r + gamma^M (1 - terminated) Q^-(s', argmax_a Q(s', a))``."""
    with torch.no_grad():
        n = td.shape[0]
        q = net(td["place_cells"])[torch.arange(n), td["action"]]
        online_next = net(td["next", "place_cells"])
        with learner.loss.target_value_network_params.to_module(learner.loss.value_network):
            target_next = net(td["next", "place_cells"])
        pick = (online_next if double else target_next).argmax(-1)
        m = td.get("steps_to_next_obs", torch.ones(n, 1)).reshape(n).float()
        alive = (~td["next", "terminated"].reshape(n)).float()
        y = td["next", "reward"].reshape(n) + GAMMA**m * alive * target_next[torch.arange(n), pick]
    return q, y


def test_double_dqn_target_equals_hand_computation() -> None:
    learner, net = _learner()
    td = _batch(12)
    q, y = _hand_targets(learner, net, td)
    _, y_vanilla = _hand_targets(learner, net, td, double=False)
    assert not torch.allclose(y, y_vanilla), "the batch must tell Double DQN from DQN"
    out = learner.loss(td)
    # DQNLoss writes the squared TD error per sample as "td_error"
    assert torch.allclose(td["td_error"].reshape(-1), (q - y) ** 2, atol=1e-5)
    assert torch.allclose(out["loss"], ((q - y) ** 2).mean(), atol=1e-5)


def test_option_discount_is_gamma_to_the_m() -> None:
    learner, net = _learner()
    steps = torch.tensor([1, 3, 10, 25, 2, 7])
    td = _batch(6, steps)
    q, y = _hand_targets(learner, net, td)
    learner.loss(td)
    assert torch.allclose(td["td_error"].reshape(-1), (q - y) ** 2, atol=1e-5)
    one_step = _batch(6)  # the same transitions discounted by gamma only must differ
    learner.loss(one_step)
    assert not torch.allclose(one_step["td_error"], td["td_error"])


@pytest.mark.parametrize("loss_function", ["l2", "smooth_l1", "l1"])
@pytest.mark.parametrize("options", [False, True])
def test_training_loss_equals_torchrl_dqn_loss_with_its_gradients(loss_function, options) -> None:
    """``td_loss`` (what training minimises) against TorchRL's ``DQNLoss`` forward on the same
    parameters: the same value and the same gradient, with and without per-sample option
    lengths and a next-state action mask."""
    torch.manual_seed(0)
    learner = DoubleDQN(
        H_DQN(3, 4, hidden=(8,)), ["place_cells"], 4, lr=1e-3, gamma=GAMMA, buffer_size=64,
        batch_size=4, loss_function=loss_function, action_mask_key="action_mask",
    )  # fmt: skip
    with torch.no_grad():
        for p in learner.loss.target_value_network_params.values(True, True):
            p.add_(0.5 * torch.randn_like(p))
    td = _batch(12, torch.tensor([1, 3, 10, 25, 2, 7] * 2) if options else None)
    td["action_mask"] = torch.ones(12, 4, dtype=torch.bool)
    td["next", "action_mask"] = torch.rand(12, 4, generator=torch.Generator().manual_seed(3)) > 0.4
    td["next", "action_mask"][:, 0] = True
    grads = []
    for loss in (learner.loss(td.clone())["loss"], learner.td_loss(td)):
        learner.optim.zero_grad(set_to_none=True)
        loss.backward()
        grads.append((float(loss.detach()), [p.grad.clone() for p in learner.online_params]))
    (reference, ref_grads), (fast, fast_grads) = grads
    assert reference > 0 and fast == pytest.approx(reference, rel=1e-6)
    for a, b in zip(ref_grads, fast_grads, strict=True):
        assert torch.allclose(a, b, atol=1e-7, rtol=1e-5)


def test_update_is_adams_step_on_the_clipped_gradient() -> None:
    """Three updates move the online parameters as Adam's textbook rule does (Kingma & Ba
    2015, bias-corrected moments) on the loss's gradient clipped to ``max_grad_norm``."""
    torch.manual_seed(0)
    lr, clip = 1e-2, 0.05
    learner = DoubleDQN(
        H_DQN(3, 4, hidden=(8,)), ["place_cells"], 4, lr=lr, gamma=GAMMA, buffer_size=64,
        batch_size=4, max_grad_norm=clip, target_update=100,
    )  # fmt: skip
    params = [p.detach().clone() for p in learner.online_params]
    m = [torch.zeros_like(p) for p in params]
    v = [torch.zeros_like(p) for p in params]
    for t in range(1, 4):
        td = _batch(6)
        learner.optim.zero_grad(set_to_none=True)
        learner.td_loss(td).backward()
        grads = [p.grad.clone() for p in learner.online_params]
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
        assert norm > clip  # the clip acts
        grads = [g * clip / (norm + 1e-6) for g in grads]
        learner.update(td)
        for i, g in enumerate(grads):
            m[i] = 0.9 * m[i] + 0.1 * g
            v[i] = 0.999 * v[i] + 0.001 * g * g
            step = lr * (m[i] / (1 - 0.9**t)) / ((v[i] / (1 - 0.999**t)).sqrt() + 1e-8)
            params[i] = params[i] - step
        for expected, p in zip(params, learner.online_params, strict=True):
            assert torch.allclose(p, expected, atol=1e-6, rtol=1e-5)


def test_learn_spends_the_credit_in_whole_batches() -> None:
    torch.manual_seed(0)
    learner = DoubleDQN(
        FlatDQN(3, 4, hidden=(8,)), ["place_cells"], 4, lr=1e-2, gamma=GAMMA, buffer_size=64,
        batch_size=4, warmup=4, updates_per_transition=0.3,
    )  # fmt: skip
    learner.extend(_batch(10))  # credit 3.0
    before = [p.clone() for p in learner.online_params]
    assert learner.learn() == 3 and learner.updates == 3 and learner.credit == pytest.approx(0.0)
    assert not all(torch.equal(a, b) for a, b in zip(before, learner.online_params, strict=True))
    assert learner.learn() == 0
    learner.extend(_batch(10), credited=4)  # relabeled copies stored with them earn nothing
    assert learner.credit == pytest.approx(1.2) and len(learner.buffer) == 20


def _replay_learner(size: str) -> DoubleDQN:
    """A learner with standardised inputs, input noise, a mask at s' and a target copy every
    5 updates: H_DQN at toy size, or L_DQN at the default recipe's size (batch 256)."""
    torch.manual_seed(0)
    if size == "toy":
        net, keys, batch = H_DQN(3, 4, hidden=(8,)), ["place_cells"], 4
    else:
        net, keys, batch = L_DQN(3, 4, 4, hidden=(128, 128)), ["place_cells", "subgoal"], 256
    net.norm.set(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([0.5, 1.5, 2.0]), clip=2.0)
    return DoubleDQN(
        net, keys, 4, lr=1e-2, gamma=GAMMA, buffer_size=4096, batch_size=batch, warmup=batch,
        updates_per_transition=0.7 * 4 / batch, target_update=4, max_grad_norm=1.0, seed=5,
        loss_function="smooth_l1", action_mask_key="action_mask",
        input_noise={"place_cells": torch.full((3,), 0.3)},
    )  # fmt: skip


@pytest.mark.parametrize("size", ["toy", "recipe"])
@pytest.mark.parametrize("options", [False, True])
def test_learn_on_replayed_features_equals_an_update_per_mini_batch(options, size) -> None:
    """``learn`` computes the sample's input features once and the target's Q-values once per
    run between target copies (on up to 5 mini-batches at once): its networks equal, to the
    bit, those of ``update`` on each mini-batch of the same sample, across target copies inside
    one call; at toy size and at the recipe's (L_DQN 128 x 128, batches of 256)."""
    fused, reference = _replay_learner(size), _replay_learner(size)
    n = 10 * fused.batch_size // 4
    td = _batch(n, torch.tensor([1, 3, 10, 25, 2] * (n // 5)) if options else None)
    td["next", "action_mask"] = torch.rand(n, 4, generator=torch.Generator().manual_seed(3)) > 0.4
    td["next", "action_mask"][:, 0] = True
    if size == "recipe":
        g = torch.Generator().manual_seed(4)
        for key in ("subgoal", ("next", "subgoal")):
            td[key] = torch.nn.functional.one_hot(torch.randint(4, (n,), generator=g), 4).float()
    size = fused.batch_size
    for _ in range(3):
        fused.extend(td.clone())
        reference.extend(td.clone())
        assert fused.learn() == 7
        samples = reference._with_noise(reference.buffer.sample(7 * size))
        for i in range(7):
            reference.update(samples[size * i : size * (i + 1)])
        reference.credit -= 7
    assert fused.target.counter == reference.target.counter and fused.updates == 21
    for net in ("qnet", "target_qnet"):
        mine, theirs = (
            list(getattr(fused, net).parameters()),
            list(getattr(reference, net).parameters()),
        )
        assert len(mine) >= 4 and all(torch.equal(a, b) for a, b in zip(mine, theirs, strict=True))
    # copied after updates 5, 10, 15 and 20: the target is one update behind
    assert not torch.equal(fused.qnet.net[0].weight, fused.target_qnet.net[0].weight)


def test_a_target_counter_beyond_the_interval_is_a_clear_error() -> None:
    learner = _replay_learner("toy")
    state = learner.state_dict()
    state["target_counter"] = 9
    with pytest.raises(ValueError, match=r"target-copy counter is 9, outside 0\.\.4"):
        _replay_learner("toy").load_state_dict(state)


def test_input_noise_perturbs_replayed_cells_by_the_given_std_and_resumes() -> None:
    def learner(noise):
        return DoubleDQN(
            FlatDQN(3, 4, hidden=(8,)), ["place_cells"], 4, lr=1e-2, gamma=GAMMA,
            buffer_size=4096, batch_size=4096, warmup=4096, seed=3, input_noise=noise,
        )  # fmt: skip

    std = torch.tensor([0.0, 0.5, 2.0])
    noisy, clean = learner({"place_cells": std}), learner(None)
    batch = _batch(4096)
    batch["next", "place_cells"] = batch["place_cells"].clone()  # s' = s: the noise tells apart
    got = noisy._with_noise(batch.clone())
    assert torch.equal(clean._with_noise(batch.clone())["place_cells"], batch["place_cells"])
    delta, delta_next = (
        got["place_cells"] - batch["place_cells"],
        got["next", "place_cells"] - batch["place_cells"],
    )
    assert torch.equal(delta[:, 0], torch.zeros(4096))  # a zero std leaves the cell as it is
    torch.testing.assert_close(delta.std(0)[1:], std[1:], rtol=0.05, atol=0)
    torch.testing.assert_close(delta_next.std(0)[1:], std[1:], rtol=0.05, atol=0)
    assert abs(float(torch.corrcoef(torch.stack([delta[:, 2], delta_next[:, 2]]))[0, 1])) < 0.05
    for key in ("action", ("next", "reward")):
        assert torch.equal(got[key], batch[key])
    # the noise generator is part of the learner's state: a resumed learner draws the same noise
    state = noisy.state_dict()
    first = noisy._with_noise(batch.clone())["place_cells"]
    resumed = learner({"place_cells": std})
    resumed.load_state_dict(state)
    assert torch.equal(resumed._with_noise(batch.clone())["place_cells"], first)
    with pytest.raises(ValueError, match=r"input_noise keys \['pose'\] are not in in_keys"):
        learner({"pose": std})


def test_learn_trains_on_the_noisy_cells() -> None:
    """The noise reaches the updates: with a zero std they equal the clean learner's, with a
    positive one they differ."""

    def trained(noise):
        torch.manual_seed(0)
        learner = DoubleDQN(
            FlatDQN(3, 4, hidden=(8,)), ["place_cells"], 4, lr=1e-2, gamma=GAMMA,
            buffer_size=64, batch_size=8, warmup=8, seed=3, input_noise=noise,
        )  # fmt: skip
        learner.extend(_batch(16))
        assert learner.learn() == 16
        return [p.detach().clone() for p in learner.online_params]

    clean = trained(None)
    silent = trained({"place_cells": torch.zeros(3)})
    noisy = trained({"place_cells": torch.full((3,), 0.5)})
    assert all(torch.equal(a, b) for a, b in zip(clean, silent, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(clean, noisy, strict=True))


def test_learner_updates_and_copies_target_every_c_steps() -> None:
    torch.manual_seed(0)
    learner = DoubleDQN(
        FlatDQN(3, 4, hidden=(8,)),
        ["place_cells"],
        4,
        lr=1e-2,
        gamma=GAMMA,
        buffer_size=64,
        batch_size=8,
        target_update=3,
        warmup=8,
    )
    learner.extend(_batch(16))
    assert learner.credit == 16.0
    online = learner.loss.value_network_params.flatten_keys()
    target = learner.loss.target_value_network_params.flatten_keys()
    weights = [k for k in online.keys() if k.endswith("weight")]  # noqa: SIM118 (a TensorDict)

    def same() -> bool:
        return all(torch.equal(online[k].data, target[k].data) for k in weights)

    assert same()
    learner.update(learner.buffer.sample(learner.batch_size))
    assert not same()  # the target lags behind the online network
    for _ in range(2):
        learner.update(learner.buffer.sample(learner.batch_size))
    assert not same()
    # a copy every C + 1 optimiser steps (target_update = C = 3)
    learner.update(learner.buffer.sample(learner.batch_size))
    assert same() and learner.updates == 4


def test_q_networks_shapes_and_standardize_clip() -> None:
    cells, goal = torch.randn(5, 30), torch.nn.functional.one_hot(torch.arange(5), 14).float()
    assert H_DQN()(cells).shape == (5, 14)
    assert L_DQN()(cells, goal).shape == (5, 8)
    assert FlatDQN()(cells).shape == (5, 8)
    norm = Standardize(2).set(torch.tensor([1.0, 2.0]), torch.tensor([2.0, 0.5]), clip=3.0)
    assert torch.allclose(
        norm(torch.tensor([[3.0, 2.5], [100.0, -100.0]])), torch.tensor([[1.0, 1.0], [3.0, -3.0]])
    )
    with pytest.raises(ValueError, match="last dimension 30"):
        H_DQN()(torch.randn(2, 29))


# ---------------------------------------------------------------------------- rewards and options
def test_reward_functions() -> None:
    r = Rewards()
    assert (r.node_change, r.subgoal, r.collision, r.step) == (-0.05, 0.2, -1.0, -0.01)
    env_reward = torch.tensor([0.0, 2.0, -1.0, 0.0])
    node, nxt = torch.tensor([1, 1, 2, 3]), torch.tensor([1, 2, 2, 4])
    assert torch.allclose(
        extrinsic_reward(env_reward, node, nxt, r), torch.tensor([0.0, 1.95, -1.0, -0.05])
    )
    reached = torch.tensor([False, True, True, False])
    collided = torch.tensor([False, False, True, True])
    assert torch.allclose(
        intrinsic_reward(reached, collided, r), torch.tensor([-0.01, 0.2, -1.0, -1.0])
    )


@pytest.mark.parametrize("smdp", [False, True])
def test_option_tracker_keeps_s0_and_discounts_the_return(smdp) -> None:
    tracker = OptionTracker(2, 3, gamma=GAMMA, smdp=smdp)
    s0 = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    tracker.begin(torch.tensor([True, True]), s0, torch.tensor([0, 1]), torch.tensor([2, 3]))
    s0[:] = -7.0  # the caller's state tensor is overwritten by later states
    rewards = [torch.tensor([0.5, -0.05]), torch.tensor([-0.05, 0.0]), torch.tensor([2.0, 1.0])]
    for r in rewards:
        tracker.record(r)
    with pytest.raises(RuntimeError, match="has not ended"):
        tracker.begin(torch.tensor([True, False]), s0, torch.tensor([0, 0]), torch.tensor([0, 0]))
    s_m = torch.full((2, 3), 9.0)
    out = tracker.end(
        torch.tensor([True, False]), s_m, torch.tensor([True, False]), torch.tensor([True, False])
    )
    assert out.shape == (1,)
    assert torch.equal(out["place_cells"][0], torch.tensor([1.0, 2.0, 3.0]))  # s_0, not s_M
    assert torch.equal(out["next", "place_cells"][0], s_m[0])
    assert int(out["action"][0]) == 2 and int(out["option_steps"][0, 0]) == 3
    # the bootstrap's discount: gamma once per option (Eq. 6), or gamma^M (semi-MDP)
    assert int(out["steps_to_next_obs"][0, 0]) == (3 if smdp else 1)
    assert math.isclose(
        float(out["next", "reward"][0, 0]), 0.5 - 0.05 * GAMMA + 2.0 * GAMMA**2, rel_tol=1e-6
    )
    assert bool(out["next", "terminated"][0, 0])
    assert tracker.active.tolist() == [False, True]


# ---------------------------------------------------------------------------- the loop's rules
@pytest.fixture
def corridor():
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    return world, cache


def _trainer(world, cache, kind="hrl", trainer_kw: dict | None = None, **env_kw):
    cfg = small_agent(kind, envs=1, eval_episodes=1)
    make_env = env_factory(cache, 4, world, step_size=0.5, **env_kw)
    protos = cache.cells[::6, 4, 0]
    return build_trainer(cfg, make_env, cache.n_cells, 4, protos, **(trainer_kw or {}))


def _force(trainer: NavigationTrainer, action: int, subgoal: int) -> None:
    trainer.low.act = lambda td, explore: torch.full(td.shape, action, dtype=torch.long)
    if trainer.high is not None:
        trainer.high.act = lambda td, explore: torch.full(td.shape, subgoal, dtype=torch.long)


def _place(env, start: tuple[float, float]) -> TensorDict:
    """Reset the (single-robot) env, move the robot to ``start`` facing east, observe it."""
    env.reset()
    state = env.base_env.get_state()
    state["pos"], state["heading"] = torch.tensor([start]), torch.zeros(1)
    env.base_env.set_state(state)
    obs = env.transform(env.base_env.observe())  # the map transform adds pc_node
    assert torch.allclose(obs["pose"][0, :2], torch.tensor(start))
    return obs


def _run(
    trainer: NavigationTrainer, start: tuple[float, float], action: int, subgoal: int, steps: int
) -> list[dict]:
    env = trainer.env
    obs = _place(env, start)
    _force(trainer, action, subgoal)
    infos = []
    for _ in range(steps):
        info, obs = trainer._step(env, obs, trainer.tracker, explore=True)
        infos.append(info)
        if bool(info["done"][0]):
            break
    return infos


def test_target_gives_plus_two_and_ends_episode_and_option(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache)
    # start at x=5 (node 2), run east; the target (8, 2) is reached within radius 2 at x >= 6
    infos = _run(trainer, (5.0, 2.0), action=0, subgoal=3, steps=10)
    last = infos[-1]
    assert bool(last["terminated"][0]) and bool(last["at_target"][0])
    assert len(infos) == 2  # x: 5 -> 5.5 -> 6.0
    assert math.isclose(float(last["r_e"][0]), 2.0, abs_tol=1e-6)  # no node change at x = 6
    assert bool(last["option_end"][0]) and bool(last["low_terminated"][0])
    high = last["high"]
    assert high.shape == (1,) and bool(high["next", "terminated"][0, 0])
    assert int(high["option_steps"][0, 0]) == 2 and int(high["steps_to_next_obs"][0, 0]) == 2
    # the first step went 5.0 -> 5.5: node 2 -> 2 (bands of 2.5), no penalty
    assert float(infos[0]["r_e"][0]) == 0.0


def test_collision_gives_minus_one_at_both_levels(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache)
    infos = _run(trainer, (2.0, 0.8), action=6, subgoal=0, steps=5)  # south into the wall
    last = infos[-1]
    assert len(infos) == 1 and bool(last["collided"][0]) and bool(last["terminated"][0])
    assert float(last["r_e"][0]) == -1.0
    assert float(last["r_i"][0]) == -1.0  # not +0.2, although the robot stays in its node 0
    assert bool(last["low_terminated"][0]) and bool(last["option_end"][0])


def test_node_change_penalty_subgoal_reward_and_step_cost(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache)
    # x = 2.0 is node 0 (bands of 2.5 units); going east, x = 2.5 enters node 1 = the subgoal
    infos = _run(trainer, (2.0, 2.0), action=0, subgoal=1, steps=1)
    info = infos[0]
    assert int(info["node"][0]) == 0 and int(info["next_node"][0]) == 1
    assert math.isclose(float(info["r_e"][0]), -0.05, abs_tol=1e-6)
    assert bool(info["reached"][0]) and math.isclose(float(info["r_i"][0]), 0.2, abs_tol=1e-6)
    assert bool(info["option_end"][0]) and not bool(info["done"][0])
    assert bool(info["low_terminated"][0])  # the low level's episode (the option) ends
    assert not bool(info["high"]["next", "terminated"][0, 0])  # the high level bootstraps
    trainer2 = _trainer(world, cache)
    infos = _run(trainer2, (5.0, 2.0), action=4, subgoal=3, steps=1)  # west, away from node 3
    assert math.isclose(float(infos[0]["r_i"][0]), -0.01, abs_tol=1e-6)
    assert not bool(infos[0]["option_end"][0])


@pytest.mark.parametrize("per", ["step", "option"])
def test_node_change_penalty_per_step_or_per_option(corridor, per) -> None:
    """East from x = 0.5 (node 0) to the subgoal node 2 (x >= 5.0), 0.5 per step: node 1 is
    entered on step 4, node 2 on step 9. Per step both changes cost -0.05; per option only
    the option's end in another node than its start (step 9)."""
    world, cache = corridor
    trainer = _trainer(world, cache, trainer_kw={"node_change_per": per})
    infos = _run(trainer, (0.5, 2.0), action=0, subgoal=2, steps=9)
    r_e = [round(float(i["r_e"][0]), 6) for i in infos]
    first = -0.05 if per == "step" else 0.0
    assert r_e == [0.0] * 3 + [first] + [0.0] * 4 + [-0.05]
    high = infos[-1]["high"]
    assert bool(infos[-1]["reached"][0]) and high.shape == (1,)
    gamma = trainer.cfg.gamma
    assert gamma == 0.99  # small_agent's (the paper's), not this file's GAMMA
    expect = -0.05 * gamma**8 + (-0.05 * gamma**3 if per == "step" else 0.0)
    assert math.isclose(float(high["next", "reward"][0, 0]), expect, rel_tol=1e-6)
    with pytest.raises(ValueError, match="node_change_per must be 'step' or 'option', got 'x'"):
        _trainer(world, cache, trainer_kw={"node_change_per": "x"})


@pytest.mark.parametrize("per", ["step", "option"])
def test_evaluation_counts_node_changes_as_the_reward_does(corridor, per) -> None:
    """Greedy evaluation from the fixed start x = 2 (node 0), forced east (0.5 per step): H_DQN
    picks node 2 first, then node 3. Node 1 is entered on step 1 (t = 0), node 2 on step 6
    (t = 5: the option's end), the target (x >= 6) on step 8 within the second option. Per
    step both entries count; per option only the first option's end in another node."""
    world, cache = corridor
    trainer = _trainer(world, cache, trainer_kw={"node_change_per": per})
    trainer.low.act = lambda td, explore: torch.zeros(td.shape, dtype=torch.long)
    subgoals = iter([2, 3])
    trainer.high.act = lambda td, explore: torch.full(td.shape, next(subgoals), dtype=torch.long)
    trainer.evaluate()
    ep = trainer.last_episodes
    assert bool(ep["success"][0]) and int(ep["length"][0]) == 8
    gamma = trainer.cfg.gamma
    expect = gamma**5 + (1.0 if per == "step" else 0.0)
    assert math.isclose(float(ep["discounted_node_changes"][0]), expect, rel_tol=1e-6)


def test_distinct_starts_names_each_robots_first_twin_and_counts_them() -> None:
    starts = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [2.0, 0.5], [1.0, 1.0], [0.0, 0.0]])
    source, copies = distinct_starts(starts)
    assert source.tolist() == [0, 1, 0, 3, 1, 0]
    assert copies.tolist() == [3, 2, 0, 1, 0, 0]


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
def test_robots_from_one_start_pose_share_one_greedy_episode(corridor, kind) -> None:
    """Each distinct start pose runs once and counts for every robot that drew it: the same
    figures, episode by episode, as stepping every robot."""
    world, cache = corridor
    trainer = _trainer(world, cache, kind, max_steps=40)
    trainer.train(episodes=6)
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=40)
    for start in ("fixed", "random"):
        runs = []
        for once in (True, False):
            env = make_env(24, start, 3)
            row = trainer.evaluate(env, seed=3, once_per_start=once)
            runs.append((row, trainer.last_episodes, trainer.last_trajectory))
            stepped = int((env.base_env.get_state()["steps"] > 0).sum())
            distinct = len(torch.unique(trainer.last_episodes["start"], dim=0))
            assert stepped == (distinct if once else 24)
        (row, episodes, traj), (row_all, episodes_all, traj_all) = runs
        assert repr(row) == repr(row_all)  # repr: NaN statistics compare equal
        assert traj == traj_all
        for key, value in episodes.items():
            assert torch.equal(value, episodes_all[key]), key
        if start == "fixed":
            assert distinct <= 8 < 24


@pytest.mark.parametrize("ends_episode", [True, False])
def test_option_times_out_after_option_steps(corridor, ends_episode) -> None:
    world, cache = corridor
    cfg = small_agent("hrl", envs=1, eval_episodes=1)
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=1000)
    trainer = build_trainer(
        cfg, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0], timeout_ends_episode=ends_episode
    )
    trainer.episodes = trainer.cfg.phase1_episodes  # phase 2: options of up to option_steps
    obs = _place(trainer.env, (2.0, 2.0))
    _force(trainer, 0, 3)
    actions = iter([2, 6] * 100)  # north, south, ...: never reaches node 3
    trainer.low.act = lambda td, explore: torch.tensor([next(actions)])
    ends, infos = [], []
    for _ in range(trainer.cfg.option_steps + 1):
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        ends.append(bool(info["option_end"][0]))
        infos.append((info, obs))
    t = trainer.cfg.option_steps - 1
    assert ends.index(True) == t  # ends on its 30th step
    info, obs = infos[t]
    high = info["high"]
    assert int(high["option_steps"][0, 0]) == 30 and bool(info["failed"][0])
    # a time-out is a failure for H_DQN (terminal, no bootstrap) or only the option's end
    flags = high["next", "terminated"][0, 0], high["next", "done"][0, 0]
    assert bool(flags[0]) == bool(flags[1]) == ends_episode
    assert bool(info["done"][0]) == bool(info["terminated"][0]) == ends_episode
    assert not bool(info["low_terminated"][0])  # L_DQN bootstraps through a time limit
    moved = not torch.allclose(obs["pose"][0, :2], info["pose"][0, :2])
    assert moved == ends_episode  # the robot restarts (random start) when the episode ends
    assert ends[-1] is False  # a new option started
    trainer.episodes = 0  # phase 1: options of up to phase1_option_steps, episodes go on
    trainer.tracker.active[:] = False
    steps = [
        trainer._step(trainer.env, obs, trainer.tracker, True)[0]
        for _ in range(trainer.cfg.phase1_option_steps)
    ]
    assert [int(i["option_end"][0]) for i in steps] == [0] * (cfg.phase1_option_steps - 1) + [1]
    assert not bool(steps[-1]["done"][0])
    assert bool(steps[-1]["high"]["next", "terminated"][0, 0]) == ends_episode


def test_episode_truncated_after_max_steps(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache, max_steps=7)
    obs = _place(trainer.env, (2.0, 2.0))
    _force(trainer, 0, 3)
    actions = iter([2, 6] * 10)
    trainer.low.act = lambda td, explore: torch.tensor([next(actions)])
    for t in range(7):
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        assert bool(info["done"][0]) == (t == 6)
    assert not bool(info["terminated"][0])  # truncation: both levels bootstrap
    assert bool(info["option_end"][0]) and not bool(info["low_terminated"][0])


def test_flat_agent_stores_extrinsic_transitions(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache, kind="ddqn")
    infos = _run(trainer, (5.0, 2.0), action=0, subgoal=0, steps=10)
    td = low_transitions(infos[-1], trainer.hierarchical)
    assert set(td.keys()) == {"place_cells", "action", "next"}
    assert float(td["next", "reward"][0, 0]) == 2.0 and bool(td["next", "terminated"][0, 0])


def test_low_level_transition_keeps_the_subgoal(corridor) -> None:
    world, cache = corridor
    trainer = _trainer(world, cache)
    infos = _run(trainer, (5.0, 2.0), action=4, subgoal=3, steps=1)
    td = low_transitions(infos[0], trainer.hierarchical)
    goal = torch.nn.functional.one_hot(torch.tensor([3]), 4).float()
    assert torch.equal(td["subgoal"], goal) and torch.equal(td["next", "subgoal"], goal)
    assert torch.equal(td["place_cells"], infos[0]["cells"])
    assert torch.equal(td["next", "place_cells"], infos[0]["next_cells"])
    assert math.isclose(float(td["next", "reward"][0, 0]), -0.01, abs_tol=1e-6)


# ---------------------------------------------------------------------------- current-node mask
@pytest.mark.parametrize("masked", [False, True])
def test_act_equals_torchrls_policy_modules_draw_for_draw(masked) -> None:
    """``DoubleDQN.act`` gives the actions of ``QValueActor`` (greedy) and ``QValueActor`` ->
    ``EGreedyModule`` (explore) from the same global random state, at an epsilon between 0 and 1,
    with and without an action mask."""
    torch.manual_seed(0)
    learner = DoubleDQN(
        H_DQN(3, 5, hidden=(8,)), ["place_cells"], 5, lr=1e-3, eps_init=0.6, eps_end=0.1,
        eps_anneal=10, action_mask_key="action_mask" if masked else None,
    )  # fmt: skip
    learner.anneal(4)  # epsilon 0.4
    n = 200
    obs = TensorDict(place_cells=torch.randn(n, 3), batch_size=[n])
    if masked:
        obs["action_mask"] = torch.rand(n, 5) < 0.6
        obs["action_mask"][:, 2] = True  # at least one allowed action
    for explore in (False, True):
        torch.manual_seed(7)
        mine = learner.act(obs, explore)
        torch.manual_seed(7)
        module = learner.policy if explore else learner.actor
        theirs = module(obs.select(*learner.act_keys).clone())["action"]
        assert mine.dtype == theirs.dtype == torch.long
        assert torch.equal(mine, theirs), explore
        if masked:
            assert bool(obs["action_mask"].gather(1, mine[:, None]).all())
    torch.manual_seed(7)
    greedy = learner.act(obs, False)
    torch.manual_seed(7)
    assert 0.2 < float((learner.act(obs, True) != greedy).float().mean()) < 0.5  # ~eps * 4/5


def test_action_mask_restricts_choices_and_the_double_dqn_target() -> None:
    torch.manual_seed(0)
    learner = DoubleDQN(
        H_DQN(3, 4, hidden=(8,)),
        ["place_cells"],
        4,
        lr=1e-3,
        gamma=GAMMA,
        buffer_size=64,
        batch_size=4,
        eps_init=1.0,
        action_mask_key="action_mask",
    )
    n = 256
    cells = torch.randn(n, 3)
    forbidden = torch.randint(4, (n,))
    mask = torch.nn.functional.one_hot(forbidden, 4) == 0
    obs = TensorDict(place_cells=cells, action_mask=mask, batch_size=[n])
    for explore in (False, True):  # greedy, and epsilon = 1 (uniformly random)
        a = learner.act(obs, explore)
        assert not bool((a == forbidden).any())
    # the target's argmax at s' only over the actions allowed there
    td = _batch(8)
    td["action_mask"] = torch.ones(8, 4, dtype=torch.bool)
    with torch.no_grad():
        online_next = learner.qnet(td["next", "place_cells"])
    best = online_next.argmax(-1)
    next_mask = torch.nn.functional.one_hot(best, 4) == 0  # forbid the unmasked argmax
    td["next", "action_mask"] = next_mask
    learner.loss(td)
    with torch.no_grad():
        with learner.loss.target_value_network_params.to_module(learner.loss.value_network):
            target_next = learner.qnet(td["next", "place_cells"])
        pick = online_next.masked_fill(~next_mask, -torch.inf).argmax(-1)
        q = learner.qnet(td["place_cells"])[torch.arange(8), td["action"]]
        alive = (~td["next", "terminated"].reshape(8)).float()
        y = td["next", "reward"].reshape(8) + GAMMA * alive * target_next[torch.arange(8), pick]
    assert torch.allclose(td["td_error"].reshape(-1), (q - y) ** 2, atol=1e-5)


@pytest.mark.parametrize("mask", [True, False])
def test_high_level_never_picks_the_current_node(corridor, mask) -> None:
    world, cache = corridor
    cfg = small_agent("hrl", envs=8, eval_episodes=2)
    make_env = env_factory(cache, 4, world, step_size=0.5)
    trainer = build_trainer(
        cfg, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0], mask_current_node=mask
    )
    obs = trainer.env.reset()
    stays, total = 0, 0
    for _ in range(200):
        need = ~trainer.tracker.active
        node = obs["pc_node"].clone()
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        stays += int((info["goal"][need] == node[need]).sum())
        total += int(need.sum())
        high = info["high"]
        if mask and high.shape[0]:  # the stored masks: s_0's node and s_M's node
            assert not bool(high["action_mask"].gather(1, high["pc_node"][:, None]).any())
            allowed_next = high["next", "action_mask"]
            assert allowed_next.shape == (high.shape[0], 4)
            assert bool((allowed_next.sum(-1) == 3).all())
    assert total > 50
    assert (stays == 0) if mask else (stays > 0)  # eps_H = 1: uniform over 4 (or 3) nodes
    table = trainer.subgoals()
    if mask:
        assert all(g != k for k, g in enumerate(table))


def test_hindsight_relabels_the_steps_into_the_entered_node(corridor) -> None:
    world, cache = corridor
    cfg = small_agent("hrl", envs=1, eval_episodes=1)
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=1000)
    protos = cache.cells[::6, 4, 0]
    trainer = build_trainer(cfg, make_env, cache.n_cells, 4, protos, hindsight=5)
    obs = _place(trainer.env, (1.0, 2.0))
    _force(trainer, 0, 3)  # east, towards node 3 (bands of 2.5: node 1 from x = 2.5)
    out = []
    for _ in range(3):  # x: 1.5, 2.0, 2.5
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        out.append(trainer._hindsight(info))
    assert [t.shape[0] for t in out] == [0, 0, 3]
    td = out[-1]  # newest first: the entering step, then the two before it
    assert bool((td["subgoal"].argmax(-1) == 1).all()) and bool((td["action"] == 0).all())
    assert td["next", "reward"].reshape(-1).tolist() == pytest.approx([0.2, -0.01, -0.01])
    assert td["next", "terminated"].reshape(-1).tolist() == [True, False, False]
    assert torch.equal(td["next", "place_cells"][1], td["place_cells"][0])  # a chain of steps
    info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)  # x = 3: no entry
    assert trainer._hindsight(info).shape[0] == 0


def _knowing_target(trainer: NavigationTrainer, node: int | None) -> NavigationTrainer:
    """The trainer as if a training episode had reached the target in ``node`` (None: never)."""
    if node is not None:
        trainer.goal_visits[node] += 1
    return trainer


@pytest.mark.parametrize("target_node", [3, None])
def test_the_target_nodes_option_ends_at_the_target(corridor, target_node) -> None:
    """Once the target's node is known (3), an option towards it ends at the target, not on
    entering the node; while it is unknown, entering the node reaches it."""
    world, cache = corridor
    cfg = small_agent("hrl", envs=1, eval_episodes=1)
    # target (8, 2) within 0.3: entering node 3 (x >= 7.5) is not reaching the target
    make_env = env_factory(cache, 4, world, step_size=0.5, target_radius=0.3)
    protos = cache.cells[::6, 4, 0]
    trainer = build_trainer(cfg, make_env, cache.n_cells, 4, protos, target_subgoal=True)
    _knowing_target(trainer, target_node)
    assert trainer.target_node == target_node
    infos = _run(trainer, (6.5, 2.0), action=0, subgoal=3, steps=5)  # east: x 7.0, 7.5, 8.0
    entering = infos[1]
    assert int(entering["next_node"][0]) == 3 and not bool(entering["at_target"][0])
    if target_node is None:  # entering the node reaches it
        assert bool(entering["reached"][0]) and bool(entering["option_end"][0])
        return
    assert not bool(entering["reached"][0]) and not bool(entering["option_end"][0])
    assert math.isclose(float(entering["r_i"][0]), -0.01, abs_tol=1e-6)
    last = infos[2]
    assert len(infos) == 3 and bool(last["at_target"][0]) and bool(last["reached"][0])
    assert math.isclose(float(last["r_i"][0]), 0.2, abs_tol=1e-6)
    # in the target's node, H_DQN may still pick it (the current-node mask exempts it)
    mask = trainer.subgoal_rules.mask(torch.tensor([3, 1]))
    assert mask.tolist() == [[True, True, True, True], [True, False, True, True]]
    table = trainer.subgoals()
    assert len(table) == 4 and all(g != k or k == 3 for k, g in enumerate(table))


def test_the_target_node_is_learned_where_training_reaches_the_target(corridor) -> None:
    """The agent is not told where the target is: it counts the node it is in whenever a
    training step ends its episode without a collision (the env's +2), and its
    :attr:`target_node` is the most frequent one: node 3 for the corridor's target (8, 2)."""
    world, cache = corridor
    make_env = env_factory(cache, 4, world, step_size=0.5, target_radius=0.3)
    trainer = build_trainer(
        small_agent("hrl", envs=1, eval_episodes=1), make_env, cache.n_cells, 4,
        target_subgoal=True,
    )  # fmt: skip
    trainer._obs = _place(trainer.env, (6.5, 2.0))
    _force(trainer, 0, 1)  # east to x = 8.0: the target
    assert trainer.target_node is None
    for _ in range(3):
        trainer._train_step()
    assert trainer.goal_visits.tolist() == [0, 0, 0, 1] and trainer.target_node == 3
    trainer.goal_visits[1] += 5  # the most frequent node wins
    assert trainer.target_node == 1
    flat = build_trainer(small_agent("ddqn"), make_env, cache.n_cells, 4, target_subgoal=True)
    assert flat.target_node is None and not flat.target_subgoal


def test_hindsight_with_a_target_node_relabels_reaching_the_target(corridor) -> None:
    world, cache = corridor
    cfg = small_agent("hrl", envs=1, eval_episodes=1)
    make_env = env_factory(cache, 4, world, step_size=0.5, target_radius=0.3)
    protos = cache.cells[::6, 4, 0]
    trainer = build_trainer(
        cfg, make_env, cache.n_cells, 4, protos, hindsight=5, target_subgoal=True
    )
    _knowing_target(trainer, 3)
    obs = _place(trainer.env, (6.5, 2.0))
    _force(trainer, 0, 1)  # east, subgoal node 1 (behind): x 7.0, 7.5 (node 3), 8.0 (target)
    out = []
    for _ in range(3):
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        out.append(trainer._hindsight(info))
    assert [t.shape[0] for t in out] == [0, 0, 3]  # entering node 3 is not reaching it
    td = out[-1]
    assert bool((td["subgoal"].argmax(-1) == 3).all())
    assert td["next", "reward"].reshape(-1).tolist() == pytest.approx([0.2, -0.01, -0.01])


@pytest.mark.parametrize("target_node", [3, None])
def test_neighbour_subgoals_follow_the_map_edges(corridor, target_node) -> None:
    """With the map's edges (a chain 0-1-2-3 here), H_DQN may pick only the current node's
    neighbours; the target's node also from itself. Random choices obey the mask too."""
    world, cache = corridor
    cfg = small_agent("hrl", envs=8, eval_episodes=2)
    make_env = env_factory(cache, 4, world, step_size=0.5)
    chain = torch.tensor([[0, 1], [2, 1], [2, 3]])
    trainer = build_trainer(
        cfg, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0],
        target_subgoal=True, subgoal_edges=chain,
    )  # fmt: skip
    _knowing_target(trainer, target_node)
    mask = trainer.subgoal_rules.mask(torch.tensor([0, 1, 2, 3]))
    expected = [
        [False, True, False, False],
        [True, False, True, False],
        [False, True, False, True],
        [False, False, True, target_node == 3],
    ]
    assert mask.tolist() == expected
    obs = trainer.env.reset()
    picked = 0
    for _ in range(100):  # eps_H = 1: uniform over the allowed nodes
        need = ~trainer.tracker.active
        node = obs["pc_node"].clone()
        info, obs = trainer._step(trainer.env, obs, trainer.tracker, explore=True)
        goal = info["goal"][need]
        assert bool(mask[node[need], goal].all())
        picked += int(need.sum())
    assert picked > 20
    table = trainer.subgoals()
    assert all(bool(mask[k, g]) for k, g in enumerate(table))


@pytest.mark.parametrize(
    ("edges", "message"),
    [
        (torch.tensor([[0, 1], [1, 2]]), r"nodes \[3\] without a neighbour"),
        (torch.tensor([[0, 4]]), r"outside \[0, 3\]: \[0, 4\]"),
        (torch.zeros(0, 2), r"must be \[E >= 1, 2\]"),
    ],
)
def test_bad_subgoal_edges_are_rejected(corridor, edges, message) -> None:
    world, cache = corridor
    make_env = env_factory(cache, 4, world, step_size=0.5)
    with pytest.raises(ValueError, match=message):
        build_trainer(small_agent("hrl"), make_env, cache.n_cells, 4, subgoal_edges=edges)
    with pytest.raises(ValueError, match="set mask_current_node=True"):
        build_trainer(
            small_agent("hrl"), make_env, cache.n_cells, 4,
            subgoal_edges=torch.tensor([[0, 1], [2, 3]]), mask_current_node=False,
        )  # fmt: skip


def test_no_return_masks_the_node_the_robot_came_from(corridor) -> None:
    """On the chain 0-1-2-3, a robot that entered node 1 from node 0 may only pick node 2; in
    the end node 3 (neighbour 2 only) the rule gives way: some subgoal must remain. The last
    node follows the walk and is forgotten when the episode ends."""
    world, cache = corridor
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=1000)
    chain = torch.tensor([[0, 1], [1, 2], [2, 3]])
    trainer = build_trainer(
        small_agent("hrl", envs=1, eval_episodes=1), make_env, cache.n_cells, 4,
        cache.cells[::6, 4, 0], subgoal_edges=chain, no_return=True,
    )  # fmt: skip
    nodes, last = torch.tensor([1, 1, 3, 2]), torch.tensor([0, -1, 2, 3])
    assert trainer.subgoal_rules.mask(nodes, last).tolist() == [
        [False, False, True, False],  # came from 0: only 2
        [True, False, True, False],  # no last node: both neighbours
        [False, False, True, False],  # dead end: going back is the only choice
        [False, True, False, False],  # came from 3: only 1
    ]
    infos = _run(trainer, (2.0, 2.0), action=0, subgoal=2, steps=2)  # x 2.0 -> 2.5: node 0 -> 1
    assert int(infos[0]["next_node"][0]) == 1 and int(trainer.tracker.last_node[0]) == 0
    assert int(infos[1]["goal"][0]) == 2  # the forced choice was allowed
    trainer.tracker.restart(torch.tensor([True]))
    assert int(trainer.tracker.last_node[0]) == -1
    with pytest.raises(ValueError, match="no_return restricts"):
        build_trainer(
            small_agent("hrl"), make_env, cache.n_cells, 4, no_return=True, mask_current_node=False
        )


def test_target_entry_ends_outside_options_on_entering_the_target_node(corridor) -> None:
    """With ``target_entry``, an option towards the target's node (3) from node 2 ends on
    entering it (+0.2); the next one, started inside it, ends at the target. Hindsight relabels
    the entering step with node 3 too. Without it (above), the first option runs on."""
    world, cache = corridor
    cfg = small_agent("hrl", envs=1, eval_episodes=1)
    make_env = env_factory(cache, 4, world, step_size=0.5, target_radius=0.3)
    protos = cache.cells[::6, 4, 0]
    trainer = build_trainer(
        cfg, make_env, cache.n_cells, 4, protos, target_subgoal=True, target_entry=True,
        hindsight=1,
    )  # fmt: skip
    _knowing_target(trainer, 3)
    infos = _run(trainer, (6.5, 2.0), action=0, subgoal=3, steps=5)  # east: x 7.0, 7.5, 8.0
    assert len(infos) == 3
    entering, last = infos[1], infos[2]
    assert int(entering["next_node"][0]) == 3 and not bool(entering["at_target"][0])
    assert bool(entering["reached"][0]) and bool(entering["option_end"][0])
    assert math.isclose(float(entering["r_i"][0]), 0.2, abs_tol=1e-6)
    assert int(last["start"][0]) == 3 and bool(last["at_target"][0]) and bool(last["reached"][0])
    her = trainer._hindsight(entering)
    assert her.shape == (1,) and int(her["subgoal"][0].argmax()) == 3
    assert float(her["next", "reward"][0, 0]) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="target_entry works with hindsight 0 or 1, got 2"):
        build_trainer(
            cfg,
            make_env,
            cache.n_cells,
            4,
            protos,
            target_subgoal=True,
            target_entry=True,
            hindsight=2,
        )


def test_option_tracker_loads_states_from_before_the_last_node_and_decisions() -> None:
    tracker = OptionTracker(2, 3, GAMMA)
    tracker.moved(torch.tensor([4, 1]), torch.tensor([5, 1]))
    state = tracker.state_dict()
    assert state["last_node"].tolist() == [4, -1]
    old = {k: v for k, v in state.items() if k != "last_node"}
    tracker.load_state_dict(old)  # a checkpoint written before the field existed
    assert tracker.last_node.tolist() == [-1, -1]
    tracker.decisions.fill_(3)
    tracker.load_state_dict({k: v for k, v in state.items() if k != "decisions"})
    assert tracker.decisions.tolist() == [0, 0]  # ... or before the decision count
    with pytest.raises(KeyError, match="OptionTracker state has no 'steps'"):
        tracker.load_state_dict({k: v for k, v in state.items() if k != "steps"})


class _ScrambledPose(Transform):
    """Replaces what the env reports of the true pose (``pose``, ``at_target``) by noise from
    its own generator: an agent that never reads them cannot tell."""

    def __init__(self) -> None:
        super().__init__(in_keys=["pose", "at_target"], out_keys=["pose", "at_target"])
        self.gen = torch.Generator().manual_seed(123)

    def _apply_transform(self, value: torch.Tensor) -> torch.Tensor:
        noise = torch.rand(value.shape, generator=self.gen) * 50
        return noise > 25 if value.dtype == torch.bool else noise

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)


@pytest.mark.parametrize(
    "input_code,filtered", [("cells", False), ("local", False), ("cells", True)]
)
def test_nothing_pose_derived_reaches_the_agent(corridor, input_code, filtered) -> None:
    """The default recipe (learned target node, hindsight, action repeat, neighbour subgoals)
    trained with the env's ``pose`` and ``at_target`` replaced by noise learns exactly the same:
    the same evaluations, losses, memories and learned target node. Only the recorded
    trajectory (Figure 10's poses) differs. With ``input_code=local`` the networks' local code
    is fitted on the cache's cells (what the robot would see), not on poses; with the place
    filter (``agent.place_filter``) its belief is carried along and read from cells only."""
    world, cache = corridor
    chain = torch.tensor([[0, 1], [1, 2], [2, 3]])
    cells = cache.cells[cache.free].reshape(-1, cache.n_cells)
    code = LocalCode.fit(cells, 8)
    place_filter = PlaceFilter.fit(cells, torch.arange(len(cells)) // 8, 8)

    def run(scramble: bool) -> NavigationTrainer:
        make = env_factory(cache, 4, world, step_size=0.5, target_radius=0.6, max_steps=80)

        def make_env(batch, start_mode, seed):
            env = make(batch, start_mode, seed)
            if filtered:
                env.transform.insert(1, PlaceFilterTransform(place_filter))
            if scramble:
                env.append_transform(_ScrambledPose())
            return env

        agent = small_agent(
            "hrl", episodes=30, envs=4, eval_every=10, eval_episodes=3, **RECIPE_RULES
        )
        agent.input_code = input_code
        setup = {
            "make_env": make_env,
            "n_cells": cache.n_cells,
            "n_nodes": 4,
            "node_cells": cache.cells[::6, 4, 0],
            "cell_stats": None,
            "edges": chain,
            "local_code": code,
        }
        trainer = make_trainer(agent, setup)
        trainer.train()
        return trainer

    plain, scrambled = run(False), run(True)
    assert plain.target_subgoal and plain.action_repeat == 8 and plain.hindsight == 1
    assert isinstance(plain.low.qnet.norm, LocalCode) == (input_code == "local")
    assert int(plain.goal_visits.sum()) > 0, "no training episode reached the target"
    assert torch.equal(plain.goal_visits, scrambled.goal_visits)
    assert len(plain.history) == len(scrambled.history) >= 3
    for a, b in zip(plain.history, scrambled.history, strict=True):
        for key in ("episode", "env_steps", "reward", "success", "length", "loss_low"):
            assert a[key] == b[key] or (a[key] != a[key] and b[key] != b[key]), key
    for level in ("low", "high"):
        x, y = getattr(plain, level).buffer, getattr(scrambled, level).buffer
        assert len(x) == len(y) > 0
        assert (x[: len(x)] == y[: len(y)]).all()
    assert plain.last_trajectory["pose"] != scrambled.last_trajectory["pose"]
    assert ("place_belief" in plain._obs) == filtered
