"""Repeated low-level actions (``action_repeat``): how long a decision lasts, what its L_DQN
transition holds (the discounted return, ``gamma^n``; or one ``gamma`` per decision), hindsight
over a decision, and the checks of bad settings. The corridor's nodes are bands of 2.5 units; a
step is 0.5 units."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.envs import World
from navhrl.trainers.action_repeat import ActionRepeat, hindsight_reward
from navhrl.trainers.navigation import NavigationTrainer
from tests.nav_worlds import CORRIDOR, build_trainer, coordinate_cache, env_factory, small_agent

GAMMA = 0.99  # small_agent's discount (the paper's)
STEP, REACHED = -0.01, 0.2


@pytest.fixture
def corridor():
    world = World(CORRIDOR)
    return world, coordinate_cache(world, 0.5, bands=4)


def _trainer(
    corridor, repeat: int, kind: str = "hrl", agent: dict | None = None, **kw
) -> NavigationTrainer:
    world, cache = corridor
    cfg = small_agent(kind, envs=1, eval_episodes=1, **(agent or {}))
    assert cfg.gamma == GAMMA
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=1000)
    return build_trainer(
        cfg, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0], action_repeat=repeat, **kw
    )


def _walk(trainer: NavigationTrainer, start, actions: list[int], subgoal: int, steps: int):
    """Place the robot at ``start``; L_DQN proposes ``actions`` in turn, H_DQN ``subgoal``."""
    env = trainer.env
    env.reset()
    state = env.base_env.get_state()
    state["pos"], state["heading"] = torch.tensor([start]), torch.zeros(1)
    env.base_env.set_state(state)
    obs = env.transform(env.base_env.observe())  # the map transform adds pc_node
    proposals = iter(actions)
    trainer.low.act = lambda td, explore: torch.tensor([next(proposals)])
    if trainer.high is not None:
        trainer.high.act = lambda td, explore: torch.tensor([subgoal])
    infos = []
    for _ in range(steps):
        info, obs = trainer._step(env, obs, trainer.tracker, True, trainer.repeat)
        infos.append(info)
    return infos


def test_hindsight_reward_known_values() -> None:
    n = torch.tensor([1, 2, 4])
    expect = [REACHED, STEP + GAMMA * REACHED, STEP * (1 + GAMMA + GAMMA**2) + GAMMA**3 * REACHED]
    got = hindsight_reward(n, GAMMA, STEP, REACHED)
    assert torch.allclose(got, torch.tensor(expect), atol=1e-7)
    assert torch.allclose(hindsight_reward(n, 1.0, STEP, REACHED), torch.tensor([0.2, 0.19, 0.17]))


def test_a_decision_repeats_its_action_until_the_node_changes(corridor) -> None:
    """From x = 0.5 (node 0) east: x = 2.5 (node 1) after 4 steps ends the decision, although
    L_DQN proposed west after the first step and the repeat allows 8."""
    trainer = _trainer(corridor, repeat=8, hindsight=1)
    infos = _walk(trainer, (0.5, 2.0), [0] + [4] * 20, subgoal=3, steps=5)
    assert [int(i["action"][0]) for i in infos] == [0, 0, 0, 0, 4]
    # the next decision (west, back into node 0) ends at once: its node changed
    assert [i["decisions"].shape[0] for i in infos] == [0, 0, 0, 1, 1]
    td = infos[3]["decisions"]
    assert int(td["steps_to_next_obs"][0, 0]) == 4 and int(td["action"][0]) == 0
    r = STEP * (1 + GAMMA + GAMMA**2 + GAMMA**3)  # node 1 is not the subgoal 3
    assert math.isclose(float(td["next", "reward"][0, 0]), r, rel_tol=1e-6)
    assert not bool(td["next", "terminated"][0, 0]) and not bool(td["next", "done"][0, 0])
    assert torch.equal(td["place_cells"], infos[0]["cells"])  # the decision's state, s
    assert torch.equal(td["next", "place_cells"], infos[3]["next_cells"])
    goal = torch.nn.functional.one_hot(torch.tensor([3]), 4).float()
    assert torch.equal(td["subgoal"], goal) and torch.equal(td["next", "subgoal"], goal)
    # hindsight: the same decision towards node 1, reached on its 4th step
    her = trainer._hindsight(infos[3])
    assert her.shape == (1,) and int(her["subgoal"][0].argmax()) == 1
    expect = STEP * (1 + GAMMA + GAMMA**2) + GAMMA**3 * REACHED
    assert math.isclose(float(her["next", "reward"][0, 0]), expect, rel_tol=1e-6)
    assert bool(her["next", "terminated"][0, 0]) and int(her["steps_to_next_obs"][0, 0]) == 4
    assert trainer._hindsight(infos[2]).shape == (0,)  # nothing ended there


def test_a_decision_lasts_at_most_repeat_steps(corridor) -> None:
    trainer = _trainer(corridor, repeat=2)
    infos = _walk(trainer, (0.5, 2.0), [0, 4, 4, 4, 4], subgoal=3, steps=4)
    assert [int(i["action"][0]) for i in infos] == [0, 0, 4, 4]  # x: 1.0, 1.5, 1.0, 0.5
    assert [i["decisions"].shape[0] for i in infos] == [0, 1, 0, 1]
    r = STEP * (1 + GAMMA)
    for i in (1, 3):
        td = infos[i]["decisions"]
        assert int(td["steps_to_next_obs"][0, 0]) == 2
        assert math.isclose(float(td["next", "reward"][0, 0]), r, rel_tol=1e-6)


def test_reaching_the_subgoal_or_colliding_ends_the_decision(corridor) -> None:
    trainer = _trainer(corridor, repeat=8)
    infos = _walk(trainer, (0.5, 2.0), [0] * 8, subgoal=1, steps=4)  # node 1 = the subgoal
    td = infos[3]["decisions"]
    r = STEP * (1 + GAMMA + GAMMA**2) + GAMMA**3 * REACHED
    assert math.isclose(float(td["next", "reward"][0, 0]), r, rel_tol=1e-6)
    assert bool(td["next", "terminated"][0, 0]) and bool(infos[3]["option_end"][0])
    trainer = _trainer(corridor, repeat=8)
    infos = _walk(trainer, (2.0, 1.0), [6] * 8, subgoal=3, steps=2)  # south: 0.5, then the wall
    td = infos[1]["decisions"]
    assert infos[0]["decisions"].shape[0] == 0 and int(td["steps_to_next_obs"][0, 0]) == 2
    assert math.isclose(float(td["next", "reward"][0, 0]), STEP - GAMMA, rel_tol=1e-6)
    assert bool(td["next", "terminated"][0, 0])


def test_discount_per_decision_sums_the_steps_and_counts_decisions_in_m(corridor) -> None:
    """``discount_unit="decision"``, repeat 2, from x = 0.5 east towards node 1 (x >= 2.5): two
    decisions of two steps; the option's M is 2 decisions (4 env steps), its node change falls
    in decision 1 (discounted once), each decision's steps are summed undiscounted."""
    trainer = _trainer(corridor, repeat=2, hindsight=1, discount_unit="decision")
    infos = _walk(trainer, (0.5, 2.0), [0] * 8, subgoal=1, steps=4)
    assert [i["decisions"].shape[0] for i in infos] == [0, 1, 0, 1]
    first, second = infos[1]["decisions"], infos[3]["decisions"]
    assert math.isclose(float(first["next", "reward"][0, 0]), 2 * STEP, rel_tol=1e-6)
    assert math.isclose(float(second["next", "reward"][0, 0]), STEP + REACHED, rel_tol=1e-6)
    assert int(first["steps_to_next_obs"][0, 0]) == int(second["steps_to_next_obs"][0, 0]) == 1
    high = infos[3]["high"]
    assert high.shape == (1,) and int(high["option_steps"][0, 0]) == 4  # env steps
    assert int(high["steps_to_next_obs"][0, 0]) == 2  # gamma^M, M = decisions
    assert math.isclose(float(high["next", "reward"][0, 0]), -0.05 * GAMMA, rel_tol=1e-6)
    her = trainer._hindsight(infos[3])  # the same decision towards node 1: undiscounted
    assert math.isclose(float(her["next", "reward"][0, 0]), STEP + REACHED, rel_tol=1e-6)
    # per env step (the default) the same walk: M = 4 steps, the change on step 4
    trainer = _trainer(corridor, repeat=2, hindsight=1)
    high = _walk(trainer, (0.5, 2.0), [0] * 8, subgoal=1, steps=4)[3]["high"]
    assert int(high["steps_to_next_obs"][0, 0]) == 4
    assert math.isclose(float(high["next", "reward"][0, 0]), -0.05 * GAMMA**3, rel_tol=1e-6)


@pytest.mark.parametrize(("unit", "timeout_step"), [("step", 3), ("decision", 6)])
def test_option_limit_counts_steps_or_decisions(corridor, unit, timeout_step) -> None:
    """An option limit of 3, repeat 2, the robot going east, west, east in node 0 (x 1.0-2.0,
    never reaching the far subgoal 3): it times out after 3 env steps, or after 3 decisions of
    2 steps each (6 env steps)."""
    limits = {"option_steps": 3, "phase1_option_steps": 3}
    trainer = _trainer(corridor, repeat=2, agent=limits, option_unit=unit)
    infos = _walk(trainer, (1.0, 2.0), [0, 0, 4, 4, 0, 0], subgoal=3, steps=timeout_step)
    failed = [bool(i["failed"][0]) for i in infos]
    assert failed == [False] * (timeout_step - 1) + [True]
    assert {int(i["next_node"][0]) for i in infos} == {0}
    assert int(infos[-1]["high"]["option_steps"][0, 0]) == timeout_step


def test_flat_agent_decisions_carry_extrinsic_rewards(corridor) -> None:
    trainer = _trainer(corridor, repeat=8, kind="ddqn")
    infos = _walk(trainer, (5.0, 2.0), [0] * 8, subgoal=0, steps=2)  # target within 2 at x = 6
    td = infos[1]["decisions"]
    assert set(td.keys()) == {"place_cells", "action", "steps_to_next_obs", "next"}
    assert math.isclose(float(td["next", "reward"][0, 0]), GAMMA * 2.0, rel_tol=1e-6)
    assert int(td["steps_to_next_obs"][0, 0]) == 2 and bool(td["next", "terminated"][0, 0])
    trainer = _trainer(corridor, repeat=8, kind="ddqn", discount_unit="decision")
    td = _walk(trainer, (5.0, 2.0), [0] * 8, subgoal=0, steps=2)[1]["decisions"]
    assert math.isclose(float(td["next", "reward"][0, 0]), 2.0, rel_tol=1e-6)  # summed
    assert int(td["steps_to_next_obs"][0, 0]) == 1


def test_training_and_greedy_evaluation_run_with_repeats(corridor) -> None:
    trainer = _trainer(corridor, repeat=4, hindsight=1)
    trainer.train(40)
    assert trainer.low.transitions > 0 and trainer.low.updates > 0
    # fewer L_DQN transitions than env steps (repeats), hindsight's on top
    assert len(trainer.low.buffer) < 2 * trainer.env_steps
    row = trainer.evaluate()
    assert row["length"] >= 1 and trainer.last_trajectory["pose"]


@pytest.mark.parametrize("unit", ["step", "decision"])
def test_evaluation_discounts_by_the_discount_unit(corridor, unit) -> None:
    """The flat agent forced east from the fixed start x = 2 (step 0.5, repeat 4, target within
    2 of x = 8): decisions of 1 step (into node 1 at 2.5), 4 steps (to 4.5), 1 step (into node 2
    at 5.0) and 2 steps (at the target, x = 6): 8 steps, 4 decisions, +2 on the last."""
    trainer = _trainer(corridor, repeat=4, kind="ddqn", discount_unit=unit)
    trainer.low.act = lambda td, explore: torch.zeros(td.shape, dtype=torch.long)  # east
    trainer.evaluate()
    ep = trainer.last_episodes
    assert bool(ep["success"][0]) and int(ep["length"][0]) == 8 and int(ep["decisions"][0]) == 4
    k = 3 if unit == "decision" else 7
    assert math.isclose(float(ep["discounted_env_return"][0]), 2 * GAMMA**k, rel_tol=1e-6)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"action_repeat": 0}, "action_repeat must be >= 1, got 0"),
        ({"action_repeat": 4, "hindsight": 3}, "hindsight 0 or 1, got hindsight=3"),
        ({"discount_unit": "episode"}, "discount_unit must be 'step' or 'decision', got 'episode'"),
        ({"option_unit": "option"}, "option_unit must be 'step' or 'decision', got 'option'"),
    ],
)
def test_bad_repeat_settings_are_rejected(corridor, kw, message) -> None:
    world, cache = corridor
    make_env = env_factory(cache, 4, world, step_size=0.5)
    with pytest.raises(ValueError, match=message):
        build_trainer(small_agent(), make_env, cache.n_cells, 4, **kw)
    with pytest.raises(ValueError, match="action_repeat must be >= 1, got -2"):
        ActionRepeat(2, 4, -2, GAMMA)
