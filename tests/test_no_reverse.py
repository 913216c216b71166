"""``agent.no_reverse``: a new low-level decision never reverses the robot's last move, while
exploring, greedy and in the Double-DQN target; a new episode starts with every move allowed."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from navhrl.envs import Layout, World
from navhrl.trainers.no_reverse import LastMoves, allowed_after, reverse_move
from tests.nav_worlds import RECIPE_RULES, build_trainer, coordinate_cache, env_factory, small_agent

ROOM = Layout(
    name="room",
    boundary=((0, 0), (12, 0), (12, 12), (0, 12)),
    start=(6.0, 6.0),
    target=(11.0, 11.0),
)


def test_allowed_after_forbids_exactly_the_reverse() -> None:
    allowed = allowed_after(torch.tensor([-1, 0, 3, 5, 4]), 8)
    expected = torch.ones(5, 8, dtype=torch.bool)
    expected[1, 4] = expected[2, 7] = expected[3, 1] = expected[4, 0] = False
    assert torch.equal(allowed, expected)
    assert reverse_move(torch.tensor([0, 1, 2, 6]), 8).tolist() == [4, 5, 6, 2]
    with pytest.raises(ValueError, match="even number of directions, got 7"):
        reverse_move(torch.tensor([0]), 7)


def test_last_moves_forget_the_move_when_the_episode_ends() -> None:
    moves = LastMoves(3, 8)
    assert bool(moves.allowed().all())
    moves.record(torch.tensor([2, 6, 1]), torch.tensor([False, True, False]))
    assert moves.move.tolist() == [2, -1, 1]
    restored = LastMoves(3, 8)
    restored.load_state_dict(moves.state_dict())
    assert torch.equal(restored.allowed(), allowed_after(torch.tensor([2, -1, 1]), 8))


def _trainer(kind: str, no_reverse: bool, **rules):
    world = World(ROOM)
    cache = coordinate_cache(world, 0.5, bands=3)
    cfg = dataclasses.replace(small_agent(kind, envs=16, eval_episodes=8), **rules)
    make_env = env_factory(cache, 3, world)
    protos = cache.cells[::8, 12, 0]
    return build_trainer(cfg, make_env, cache.n_cells, 3, protos, no_reverse=no_reverse)


def _record_moves(trainer) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Wrap ``trainer._step`` to record every robot's move and episode end at each step (with
    ``no_reverse``, checking that each step gets the robots' last moves)."""
    actions, dones = [], []
    step = trainer._step

    def recording(*args, **kwargs):
        if trainer.no_reverse:
            assert args[-1] is not None or kwargs.get("moves") is not None
        info, obs = step(*args, **kwargs)
        actions.append(info["action"].clone())
        dones.append(info["done"].clone())
        return info, obs

    trainer._step = recording
    return actions, dones


def _executed_moves(trainer, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The moves every robot made at each of ``steps`` training steps, and where episodes
    ended."""
    actions, dones = _record_moves(trainer)
    trainer.run_steps(steps)
    return torch.stack(actions), torch.stack(dones)


def _reversals(actions: torch.Tensor, dones: torch.Tensor) -> int:
    """Moves that reverse the same robot's previous move within an episode."""
    back = actions[1:] == reverse_move(actions[:-1], 8)
    return int((back & ~dones[:-1]).sum())


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
@pytest.mark.parametrize("repeat", [1, 8])
def test_exploring_robots_never_reverse_their_last_move(kind, repeat) -> None:
    rules = {"action_repeat": repeat, "discount_unit": "decision" if repeat > 1 else "step"}
    steps = 60 if repeat == 1 else 120
    free = _trainer(kind, no_reverse=False, **rules)
    assert _reversals(*_executed_moves(free, steps)) > 5  # a random decision reverses one in 8
    trainer = _trainer(kind, no_reverse=True, **rules)
    actions, dones = _executed_moves(trainer, steps)
    assert _reversals(actions, dones) == 0
    assert bool(dones.any())  # the rule restarts with the episodes


def test_stored_transitions_allow_every_move_but_the_reverse_at_s_next() -> None:
    rules = {k: v for k, v in RECIPE_RULES.items() if k not in ("neighbour_subgoals", "no_reverse")}
    trainer = _trainer("hrl", no_reverse=True, **rules)  # hindsight, repeats, the target node
    trainer.run_steps(120)
    stored = trainer.low.buffer[: len(trainer.low.buffer)]
    assert len(stored) > 0
    assert torch.equal(stored["next", "action_mask"], allowed_after(stored["action"], 8))
    assert trainer.low.updates > 0  # the masked targets were computed from them


def test_greedy_evaluation_never_reverses_and_checkpoints_keep_the_last_moves() -> None:
    trainer = _trainer("hrl", no_reverse=True)
    step = trainer._step
    actions, dones = _record_moves(trainer)
    trainer.evaluate()
    assert _reversals(torch.stack(actions), torch.stack(dones)) == 0
    trainer._step = step
    trainer.run_steps(30)
    clone = _trainer("hrl", no_reverse=True)
    clone.load_state_dict(trainer.state_dict())
    assert torch.equal(clone.moves.move, trainer.moves.move)
    without = _trainer("hrl", no_reverse=False).state_dict()
    with pytest.raises(ValueError, match="no last moves but agent.no_reverse"):
        trainer.load_state_dict(without)
