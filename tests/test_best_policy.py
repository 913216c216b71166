"""The policy a run keeps: the best on the validation starts, found without changing training."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from navhrl.envs import World
from navhrl.trainers.best_policy import BestPolicy
from tests.nav_worlds import CORRIDOR, build_trainer, coordinate_cache, env_factory, small_agent


def _net(value: float) -> nn.Linear:
    net = nn.Linear(2, 2)
    with torch.no_grad():
        net.weight.fill_(value)
        net.bias.fill_(value)
    return net


def test_best_policy_keeps_the_highest_success_then_reward_then_the_later() -> None:
    best = BestPolicy()
    visits = torch.tensor([0, 3])
    assert best.offer(0, 0.5, 1.0, {"low": _net(1.0)}, visits)
    assert not best.offer(10, 0.5, 0.9, {"low": _net(2.0)}, visits)  # same success, less reward
    assert best.offer(20, 0.5, 1.0, {"low": _net(3.0)}, visits + 1)  # a tie: the later one
    assert not best.offer(30, 0.25, 5.0, {"low": _net(4.0)}, visits)  # less success
    assert best.summary() == {"episode": 20, "success": 0.5, "reward": 1.0}
    target = _net(0.0)
    assert torch.equal(best.restore({"low": target}), torch.tensor([1, 4]))
    assert bool((target.weight == 3.0).all())
    copy = BestPolicy()
    copy.load_state_dict(best.state_dict())
    assert copy.summary() == best.summary()
    with pytest.raises(RuntimeError, match="no policy was validated yet"):
        BestPolicy().restore({"low": target})


def _trainer(validation: int, kind: str = "hrl"):
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    cfg = dataclasses.replace(
        small_agent(kind, envs=4, eval_episodes=2, episodes=16), validation_episodes=validation
    )
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=120)
    return build_trainer(cfg, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0])


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
def test_validation_keeps_the_best_policy_and_leaves_training_alone(kind) -> None:
    plain, validated = _trainer(0, kind), _trainer(6, kind)
    plain.train()
    validated.train()
    columns = ("episode", "env_steps", "reward", "success", "length", "loss_low")
    assert [{k: repr(r[k]) for k in columns} for r in plain.history] == [
        {k: repr(r[k]) for k in columns} for r in validated.history
    ]  # repr: NaN losses before the first update compare equal
    for a, b in zip(plain.low.qnet.parameters(), validated.low.qnet.parameters(), strict=True):
        assert torch.equal(a, b)
    rows = validated.history
    order = [(r["val_success"], r["val_reward"], i) for i, r in enumerate(rows)]
    expected = rows[max(order)[2]]
    kept = validated.keep_best_policy()
    assert kept == {
        "episode": expected["episode"],
        "success": expected["val_success"],
        "reward": expected["val_reward"],
    }
    again = validated.evaluate(validated.validation_env, seed=validated.validation_seed)
    assert (again["success"], again["reward"]) == (kept["success"], kept["reward"])
    assert plain.keep_best_policy()["success"] is None  # without validation: the last policy
    clone = _trainer(6, kind)
    clone.load_state_dict(validated.state_dict())
    assert clone.best.summary() == kept


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
def test_both_evaluations_in_one_loop_give_each_its_own_episodes(kind) -> None:
    """The fixed-start evaluation and the validation, stepped as one batch, give every figure
    (success, reward, length, option statistics) and episode of the two evaluations run apart."""
    trainer = _trainer(6, kind)
    trainer.train()
    fixed, val = (trainer._row(*part) for part in trainer._validated_episodes())
    joint_episodes = trainer.last_episodes
    alone_val = trainer.evaluate(trainer.validation_env, seed=trainer.validation_seed)
    alone_fixed = trainer.evaluate()
    assert {k: repr(v) for k, v in fixed.items()} == {k: repr(v) for k, v in alone_fixed.items()}
    assert {k: repr(v) for k, v in val.items()} == {k: repr(v) for k, v in alone_val.items()}
    for key, value in trainer.last_episodes.items():
        assert torch.equal(joint_episodes[key], value), key
    assert val["length"] > 0 and fixed["length"] > 0
