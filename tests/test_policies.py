"""The agents' policies as TensorDict modules (navhrl/agents): known answers on Q-networks whose
values are set by hand, the option and move state read from and written to the tensordict, and
greedy or epsilon-greedy acting by TorchRL's exploration type."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navhrl.agents import FlatPolicy, HeldMove, HierarchicalPolicy, exploring
from navhrl.modules.qnets import H_DQN, L_DQN, FlatDQN
from navhrl.trainers.learner import DoubleDQN
from navhrl.trainers.subgoals import SubgoalRules

N_CELLS, N_NODES, N_MOVES = 3, 4, 8


def _fixed_q(net: torch.nn.Module, values: torch.Tensor) -> torch.nn.Module:
    """``net`` with its last layer set to output ``values`` whatever the input."""
    last = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(values)
    return net


def _learner(net, keys, n_actions, mask_key=None, eps=1.0) -> DoubleDQN:
    return DoubleDQN(
        net, keys, n_actions, lr=1e-3, eps_init=eps, eps_end=eps, eps_anneal=10,
        action_mask_key=mask_key,
    )  # fmt: skip


def _hierarchy(mask_subgoals=True, masked_moves=False, no_return=False):
    torch.manual_seed(0)
    high_q = torch.tensor([0.0, 1.0, 2.0, 3.0])  # the highest allowed node wins
    move_q = torch.arange(N_MOVES, dtype=torch.float32)  # the highest allowed move wins
    high = _learner(
        _fixed_q(H_DQN(N_CELLS, N_NODES, (8,)), high_q), ["place_cells"], N_NODES,
        "action_mask" if mask_subgoals else None,
    )  # fmt: skip
    low = _learner(
        _fixed_q(L_DQN(N_CELLS, N_NODES, N_MOVES, (8,)), move_q), ["place_cells", "subgoal"],
        N_MOVES, "action_mask" if masked_moves else None,
    )  # fmt: skip
    rules = SubgoalRules(N_NODES, no_return=no_return)
    return HierarchicalPolicy(high, low, rules, N_NODES, mask_subgoals, masked_moves)


def _obs(node, active, subgoal, last=None, **extra) -> TensorDict:
    n = len(node)
    option = TensorDict(
        active=torch.tensor(active),
        subgoal=torch.tensor(subgoal),
        last_node=torch.tensor(last if last is not None else [-1] * n),
        batch_size=[n],
    )
    return TensorDict(
        place_cells=torch.randn(n, N_CELLS), pc_node=torch.tensor(node), option=option,
        **extra, batch_size=[n],
    )  # fmt: skip


def test_greedy_high_level_picks_only_for_ended_options_and_never_the_current_node() -> None:
    policy = _hierarchy()
    td = _obs(node=[3, 0, 2], active=[False, False, True], subgoal=[0, 0, 1])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td)
    # robot 0 is in node 3 (the best), so it picks 2; robot 1 picks 3; robot 2 keeps its 1
    assert out["option", "subgoal"].tolist() == [2, 3, 1]
    assert out["option", "begin"].tolist() == [True, True, False]
    assert torch.equal(
        out["subgoal"], torch.nn.functional.one_hot(torch.tensor([2, 3, 1]), 4).float()
    )
    assert out["action"].tolist() == [7, 7, 7]


def test_no_return_mask_and_the_reverse_move_mask_come_from_the_tensordict() -> None:
    policy = _hierarchy(masked_moves=True, no_return=True)
    allowed = torch.ones(2, N_MOVES, dtype=torch.bool)
    allowed[0, 7] = False  # robot 0's last move was the reverse of move 7
    td = _obs(node=[0, 0], active=[False, False], subgoal=[0, 0], last=[3, -1])
    td["move"] = TensorDict(allowed=allowed, batch_size=[2])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td)
    assert out["option", "subgoal"].tolist() == [2, 3]  # robot 0 came from node 3
    assert out["action"].tolist() == [6, 7]


def test_high_level_draws_nothing_while_every_option_runs() -> None:
    """With every option in flight only L_DQN acts: the random draws of exploring are its own
    (so the epsilon-greedy draws of a run do not depend on how the two levels are wrapped)."""
    policy = _hierarchy()
    td = _obs(node=[0, 1], active=[True, True], subgoal=[2, 3])
    torch.manual_seed(5)
    out = policy(td)
    after_policy = torch.get_rng_state()
    torch.manual_seed(5)
    low_in = TensorDict(place_cells=td["place_cells"], subgoal=out["subgoal"], batch_size=[2])
    alone = policy.low.act(low_in, True)
    assert torch.equal(after_policy, torch.get_rng_state())
    assert torch.equal(out["action"], alone)
    assert td["option", "begin"].tolist() == [False, False]


def test_exploration_type_switches_between_epsilon_greedy_and_greedy() -> None:
    policy = _hierarchy()  # epsilon 1 at both levels: uniformly random when exploring
    n = 400
    td = _obs(node=[0] * n, active=[False] * n, subgoal=[0] * n)
    assert exploring()  # no exploration type set: explore, as TorchRL's modules do
    explored = policy(td.clone())
    assert len(set(explored["action"].tolist())) == N_MOVES
    subgoals = set(explored["option", "subgoal"].tolist())
    assert subgoals == {1, 2, 3}  # random among the allowed: never the current node 0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert not exploring()
        greedy = policy(td.clone())
    assert set(greedy["action"].tolist()) == {7}
    assert set(greedy["option", "subgoal"].tolist()) == {3}


def test_flat_policy_and_held_move() -> None:
    torch.manual_seed(0)
    move_q = -torch.arange(N_MOVES, dtype=torch.float32)  # move 0 is the best
    low = _learner(_fixed_q(FlatDQN(N_CELLS, N_MOVES, (8,)), move_q), ["place_cells"], N_MOVES)
    policy = TensorDictSequential(FlatPolicy(low, masked_moves=False), HeldMove())
    td = TensorDict(
        place_cells=torch.randn(3, N_CELLS),
        move=TensorDict(
            held=torch.tensor([True, False, True]), held_action=torch.tensor([5, 2, 3]),
            batch_size=[3],
        ),
        batch_size=[3],
    )  # fmt: skip
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td)
    assert out["action"].tolist() == [5, 0, 3]
    assert out["move", "begin"].tolist() == [False, True, False]


@pytest.mark.parametrize("policy_kind", ["hrl", "ddqn"])
def test_policies_read_only_their_in_keys_and_no_pose(policy_kind) -> None:
    """What a policy reads is what the robot perceives and its own past choices: it acts on a
    tensordict that holds its ``in_keys`` alone (no ``pose``) and writes its ``out_keys``."""
    allowed = torch.ones(3, N_MOVES, dtype=torch.bool)
    allowed[:, 0] = False
    if policy_kind == "hrl":
        policy = _hierarchy(masked_moves=True)
        td = _obs(node=[0, 1, 2], active=[False, True, False], subgoal=[0, 3, 0])
    else:
        move_q = -torch.arange(N_MOVES, dtype=torch.float32)  # move 0 is the best, but masked
        net = _fixed_q(FlatDQN(N_CELLS, N_MOVES, (8,)), move_q)
        low = _learner(net, ["place_cells"], N_MOVES, "action_mask")
        policy = FlatPolicy(low, masked_moves=True)
        td = TensorDict(place_cells=torch.randn(3, N_CELLS), batch_size=[3])
    td["move"] = TensorDict(allowed=allowed, batch_size=[3])
    td["pose"] = torch.randn(3, 3)
    read = {k if isinstance(k, str) else k[0] for k in policy.in_keys}
    assert read <= {"place_cells", "pc_node", "option", "move"}
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td.select(*policy.in_keys))
    assert "pose" not in out
    for key in policy.out_keys:
        assert key in out.keys(include_nested=True)
    expected = [7, 7, 7] if policy_kind == "hrl" else [1, 1, 1]  # the best allowed move
    assert out["action"].tolist() == expected


def test_agent_step_records_what_the_policy_begins() -> None:
    """``AgentStep._act``: the options and decisions that the policy begins reach the trackers;
    a robot whose decision is in flight keeps its move while its new option is recorded."""
    from navhrl.trainers.action_repeat import ActionRepeat
    from navhrl.trainers.agent_step import AgentStep
    from navhrl.trainers.no_reverse import LastMoves
    from navhrl.trainers.options import OptionTracker, Rewards

    policy = _hierarchy(masked_moves=True)
    step = AgentStep(
        policy.low, policy.high, policy.rules, Rewards(), N_NODES, option_steps=100,
        phase1_option_steps=30, mask_current_node=True, timeout_ends_episode=True,
        change_per_option=True, options_in_decisions=True,
    )  # fmt: skip
    n = 3
    tracker = OptionTracker(n, N_CELLS, 0.99)
    repeat = ActionRepeat(n, N_CELLS, 8, 0.99, N_NODES)
    moves = LastMoves(n, N_MOVES)
    moves.record(torch.tensor([3, 3, 3]), torch.zeros(n, dtype=torch.bool))  # reverse of 3: 7
    tracker.begin(torch.tensor([False, False, True]), torch.zeros(n, N_CELLS),
                  torch.zeros(n, dtype=torch.long), torch.tensor([0, 0, 1]))  # fmt: skip
    repeat.begin(torch.tensor([True, False, False]), torch.tensor([5, 0, 0]),
                 torch.zeros(n, N_CELLS), torch.zeros(n, dtype=torch.long))  # fmt: skip
    obs = TensorDict(place_cells=torch.randn(n, N_CELLS), pc_node=torch.tensor([3, 0, 2]),
                     batch_size=[n])  # fmt: skip
    action, subgoal = step._act(obs, tracker, False, repeat, moves)
    assert tracker.subgoal.tolist() == [2, 3, 1]  # robots 0, 1 begin options; 2 keeps its own
    assert bool(tracker.active.all()) and bool(repeat.active.all())
    assert action.tolist() == [5, 6, 6]  # robot 0 holds 5; the others: 7 is the reverse of 3
    assert repeat.action.tolist() == [5, 6, 6]
    assert repeat.subgoal.tolist() == [-1, 3, 1]  # robot 0's decision began before its option
    assert torch.equal(subgoal, torch.nn.functional.one_hot(tracker.subgoal, N_NODES).float())
    with pytest.raises(ValueError, match="no_reverse"):
        step._act(obs, tracker, False, repeat, None)
