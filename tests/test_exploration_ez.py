"""Temporally-extended epsilon-greedy (ez-greedy): known answers."""

from __future__ import annotations

import pytest
import torch

from navhrl.modules.exploration import ExtendedEpsilonGreedy, zeta_probabilities


def test_zeta_probabilities_known_values() -> None:
    p = zeta_probabilities(3, mu=2.0)
    z = 1 + 1 / 4 + 1 / 9
    assert torch.allclose(p, torch.tensor([1, 1 / 4, 1 / 9], dtype=torch.float64) / z)
    assert zeta_probabilities(1).tolist() == [1.0]
    with pytest.raises(ValueError, match="max_repeat must be >= 1"):
        zeta_probabilities(0)


def test_eps_zero_is_greedy_and_eps_one_repeats_random_actions() -> None:
    torch.manual_seed(0)
    ez = ExtendedEpsilonGreedy(4, n_actions=8, max_repeat=1)
    greedy = torch.tensor([1, 2, 3, 4])
    assert torch.equal(ez(greedy, 0.0), greedy)
    # max_repeat = 1: plain epsilon-greedy, every step a fresh random draw with eps = 1
    runs = ExtendedEpsilonGreedy(2000, 8, max_repeat=1)
    a, b = (
        runs(torch.zeros(2000, dtype=torch.long), 1.0),
        runs(torch.zeros(2000, dtype=torch.long), 1.0),
    )
    assert 0.8 < float((a != b).float().mean()) < 0.95  # 7/8 differ


def test_run_lengths_follow_the_truncated_zeta_distribution() -> None:
    torch.manual_seed(1)
    n, k = 4000, 5
    ez = ExtendedEpsilonGreedy(n, n_actions=8, max_repeat=k)
    greedy = torch.full((n,), -1, dtype=torch.long)  # never chosen by a random draw
    first = ez(greedy, 1.0)  # every robot starts a run of length L on this step
    lengths = torch.ones(n, dtype=torch.long)
    same = torch.ones(n, dtype=torch.bool)
    for _ in range(k - 1):
        a = ez(greedy, 0.0)  # eps 0: after its run a robot acts greedily (-1)
        same &= a == first
        lengths += same.long()
    expected = (torch.arange(1, k + 1) * zeta_probabilities(k)).sum()
    assert abs(float(lengths.float().mean()) - float(expected)) < 0.06
    assert float((lengths == 1).float().mean()) == pytest.approx(
        float(zeta_probabilities(k)[0]), abs=0.03
    )


def test_stop_ends_runs_and_state_round_trips() -> None:
    torch.manual_seed(2)
    ez = ExtendedEpsilonGreedy(3, 8, max_repeat=50, mu=0.5)  # long runs
    greedy = torch.full((3,), -1, dtype=torch.long)
    ez(greedy, 1.0)
    state = ez.state_dict()
    ez.stop(torch.tensor([True, False, True]))
    out = ez(greedy, 0.0)
    assert out[0] == -1 and out[2] == -1
    other = ExtendedEpsilonGreedy(3, 8, max_repeat=50, mu=0.5)
    other.load_state_dict(state)
    assert torch.equal(other.left, state["left"]) and torch.equal(other.action, state["action"])
    with pytest.raises(ValueError, match="for 3 robots"):
        ExtendedEpsilonGreedy(4, 8, 5).load_state_dict(state)
    with pytest.raises(ValueError, match="greedy actions must have shape"):
        ez(torch.zeros(5, dtype=torch.long), 0.5)
