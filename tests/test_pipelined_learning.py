"""Learning in a forked process beside acting: the inline loop's updates, one step behind."""

from __future__ import annotations

import dataclasses
import multiprocessing

import pytest
import torch

from navhrl.trainers.best_policy import copy_weights
from navhrl.trainers.forked_worker import can_fork
from navhrl.trainers.navigation import NavigationTrainer
from tests.nav_worlds import (
    checkpoints_in_order,
    corridor_recipe_trainer,
    same,
    small_agent,
)

pytestmark = [
    pytest.mark.skipif(not can_fork(torch.device("cpu")), reason="needs fork (Linux)"),
    pytest.mark.usefixtures("one_torch_thread"),
]


def _trainer(kind: str, pipelined: bool, random_acting: bool = False):
    """:func:`corridor_recipe_trainer`, inline evaluations; ``random_acting``: epsilon 1 at both
    levels, so that acting never reads the weights (and H_DQN learning from its 16th option
    transition on)."""
    cfg = small_agent(kind, envs=4, eval_episodes=2, episodes=30, eval_every=5, checkpoint_every=5)
    if random_acting:
        cfg.low = dataclasses.replace(cfg.low, eps_end=1.0)
        cfg.high = dataclasses.replace(cfg.high, eps_end=1.0, warmup=16, batch_size=8)
    return corridor_recipe_trainer(
        kind, cfg, background_evaluation=False, pipelined_learning=pipelined
    )


def _state(trainer) -> dict:
    state = trainer.state_dict()
    state.pop("timings")
    for name, learner in trainer._learners().items():
        state[f"buffer_{name}"] = learner.buffer_tree()
    return state


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
def test_with_acting_blind_to_the_weights_the_forked_learners_learn_as_inline(
    tmp_path, kind
) -> None:
    """Epsilon 1 (acting never reads the weights): every transition is the inline loop's, so
    the forked learners' updates, the evaluations (the pipeline drained before each), the
    checkpoints and the final state (networks, optimisers, memories, counters) are too."""
    inline, forked = _trainer(kind, False, True), _trainer(kind, True, True)
    inline.train(checkpoint_dir=tmp_path / "inline")
    forked.train(checkpoint_dir=tmp_path / "forked")
    assert inline.low.updates > 0 and inline.low.epsilon == 1.0
    if kind == "hrl":
        assert inline.high.updates > 0
    assert same(forked.history, inline.history)
    assert same(_state(forked), _state(inline))
    names = sorted(p.name for p in (tmp_path / "inline").glob("ep-*"))
    assert names == sorted(p.name for p in (tmp_path / "forked").glob("ep-*"))


def test_learning_beside_acting_is_reproducible_and_resumes_exactly(tmp_path) -> None:
    """With the recipe's epsilon: two runs of a seed agree (one of them writing no
    checkpoints), and the run resumed from a checkpoint is the uninterrupted run."""
    full, again = _trainer("hrl", True), _trainer("hrl", True)
    full.train(checkpoint_dir=tmp_path / "full")
    again.train()
    assert same(full.history, again.history)
    assert same(_state(full), _state(again))
    part = _trainer("hrl", True)
    part.train(20, tmp_path / "part")
    resumed = _trainer("hrl", True)
    resumed.load(checkpoints_in_order(tmp_path / "part")[0])
    assert resumed.episodes < 20
    resumed.train(checkpoint_dir=tmp_path / "resumed")
    assert same(resumed.history, full.history)
    assert same(_state(resumed), _state(full))


def test_the_policy_acts_with_the_weights_of_two_steps_before() -> None:
    """Acting blind to the weights, step by step: after step k the forked learners' acting
    networks hold the inline learners' weights after step k - 1 (the updates of step k run
    while step k + 1 acts)."""
    inline, forked = _trainer("ddqn", False, True), _trainer("ddqn", True, True)
    weights = []
    for trainer in (inline, forked):
        trainer._obs = trainer.env.reset()
    torch.manual_seed(0)
    for _ in range(40):
        inline._train_step()
        weights.append(copy_weights(inline.low.qnet))
    torch.manual_seed(0)
    lagged = 0
    with forked._learning_beside_acting():
        for k in range(40):
            forked._train_step()
            acting = copy_weights(forked.low.qnet)
            if k > 0:
                assert same(acting, weights[k - 1]), k
                lagged += not same(weights[k - 1], weights[k])
    assert lagged > 10  # steps whose own updates the acting networks did not have yet
    assert same(copy_weights(forked.low.qnet), weights[-1])  # settled at the end


def test_a_failing_learner_process_is_raised_with_its_traceback() -> None:
    """The child's error comes back with its traceback; the process has ended, and the
    trainer, whose learners are now behind, refuses to save or train on."""
    trainer = _trainer("ddqn", True)
    trainer.low.learn_from = lambda *a: (_ for _ in ()).throw(ValueError("a broken learner"))
    with pytest.raises(RuntimeError, match="a broken learner"):
        trainer.train()
    assert multiprocessing.active_children() == []
    for again in (trainer.train, lambda: trainer.save("unused")):
        with pytest.raises(RuntimeError, match="load the last checkpoint"):
            again()


def test_pipelined_learning_needs_a_cpu_trainer() -> None:
    cfg = dataclasses.replace(small_agent("ddqn"), pipelined_learning=True)
    with pytest.raises(ValueError, match="pipelined_learning=true needs a CPU trainer"):
        NavigationTrainer(cfg, None, 4, 4, device="meta")  # type: ignore[arg-type]
