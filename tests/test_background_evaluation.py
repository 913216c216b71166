"""Training-time evaluations in a forked process: the same run as with inline evaluations."""

from __future__ import annotations

import multiprocessing
import os

import pytest
import torch

import navhrl.trainers.navigation as navigation
from navhrl.trainers.background_evaluation import EvaluationRunner
from navhrl.trainers.forked_worker import can_fork
from tests.nav_worlds import (
    checkpoints_in_order,
    corridor_recipe_trainer,
    same,
)

pytestmark = [
    pytest.mark.skipif(not can_fork(torch.device("cpu")), reason="needs fork (Linux)"),
    pytest.mark.usefixtures("one_torch_thread"),
]


def _trainer(kind: str, background: bool):
    return corridor_recipe_trainer(kind, background_evaluation=background)


@pytest.mark.parametrize("kind", ["hrl", "ddqn"])
def test_background_evaluations_give_the_run_of_inline_ones(tmp_path, monkeypatch, kind) -> None:
    """Learning curve (every column, in order), Table 1, the kept policy, the last evaluation's
    episodes, the networks and the final checkpoint's state: the same with the evaluations in a
    forked process as inline."""
    runners: list[EvaluationRunner] = []

    class Recorded(EvaluationRunner):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            runners.append(self)

    monkeypatch.setattr(navigation, "EvaluationRunner", Recorded)
    monkeypatch.setattr(navigation, "cores_for", lambda *_: True)  # as with threads=1
    inline, forked = _trainer(kind, False), _trainer(kind, True)
    rows = {"inline": [], "forked": []}
    inline.train(checkpoint_dir=tmp_path / "inline", on_eval=rows["inline"].append)
    forked.train(checkpoint_dir=tmp_path / "forked", on_eval=rows["forked"].append)
    assert [r.background for r in runners] == [False, True]
    assert multiprocessing.active_children() == []  # the evaluation process has ended
    assert len(inline.history) == 7 and inline.history[-1]["episode"] >= 30
    if kind == "hrl":  # the evaluations act on the learned target node
        assert inline.target_subgoal and int(inline.goal_visits.sum()) > 0
    assert [list(r) for r in forked.history] == [list(r) for r in inline.history]
    assert same(forked.history, inline.history)
    assert same(rows["forked"], rows["inline"]) and len(rows["forked"]) == 7
    assert same(forked.subgoal_table, inline.subgoal_table)
    assert forked.best.summary() == inline.best.summary()
    assert same(forked.best.weights, inline.best.weights)
    assert same(forked.last_episodes, inline.last_episodes)
    assert same(forked.last_trajectory, inline.last_trajectory)
    state = [t.state_dict() for t in (inline, forked)]
    for s in state:
        s.pop("timings")
    assert same(state[0], state[1])
    assert inline.keep_best_policy() == forked.keep_best_policy()


def test_a_forked_evaluation_acts_on_the_policy_and_target_node_it_is_sent() -> None:
    """A process forked before training evaluates the trained policy and learned target node of
    the request (every figure of both evaluations, the episodes), not those it was forked with;
    the evaluation is pending until collected."""
    trainer = _trainer("hrl", True)
    results: list[dict] = []
    runner = EvaluationRunner(trainer, True, None)  # forked from the untrained trainer
    try:
        trainer.train()
        assert int(trainer.goal_visits.sum()) > 0
        trainer._record_evaluation = lambda pending, result, *_: results.append(result)
        runner.start()
        assert runner.in_flight is not None and results == []
        runner.collect(wait=True)
        assert runner.in_flight is None and len(results) == 1
    finally:
        runner.close()
    inline = trainer._evaluation_result(trainer._evaluation_request()["request"])
    assert same(results[0]["parts"], inline["parts"])
    assert same(results[0]["last_episodes"], inline["last_episodes"])


def test_a_failing_background_evaluation_is_raised_with_its_traceback() -> None:
    trainer = _trainer("ddqn", True)

    def broken(*args, **kwargs):
        raise ValueError("a broken evaluation env")

    trainer._greedy_episodes = broken  # the forked copy inherits it
    runner = EvaluationRunner(trainer, True, None)
    try:
        runner.start()
        with pytest.raises(RuntimeError, match="a broken evaluation env"):
            runner.collect(wait=True)
    finally:
        runner.close()


def test_a_run_resumed_with_an_evaluation_in_flight_is_the_same_run(tmp_path, monkeypatch) -> None:
    """A checkpoint written while an evaluation is in flight holds its request: the run resumed
    from it evaluates that request first and is the uninterrupted run (curve, kept policy,
    state), with inline evaluations too."""
    monkeypatch.setattr(navigation, "cores_for", lambda *_: True)
    full = _trainer("hrl", True)
    full.train(checkpoint_dir=tmp_path / "full")
    part = _trainer("hrl", True)
    part.train(20, tmp_path / "part")
    older = checkpoints_in_order(tmp_path / "part")[0]
    for background in (True, False):
        resumed = _trainer("hrl", background)
        resumed.load(older)
        assert resumed.resumed_evaluation is not None
        episode = resumed.resumed_evaluation["request"]["episode"]
        assert episode == resumed.episodes
        assert episode not in [r["episode"] for r in resumed.history]
        resumed.train(checkpoint_dir=tmp_path / f"resumed-{background}")
        assert resumed.resumed_evaluation is None
        assert same(resumed.history, full.history)
        assert resumed.best.summary() == full.best.summary()
        state = [t.state_dict() for t in (full, resumed)]
        for s in state:
            s.pop("timings")
        assert same(state[0], state[1])


def test_an_older_held_evaluation_runs_as_of_its_request_and_leaves_the_trainer_alone() -> None:
    """A held request from an earlier episode (evaluations and checkpoints at other intervals)
    is evaluated as of that episode, inline too, and the trainer keeps its own networks,
    counts and target-node counts."""
    trainer = _trainer("hrl", False)
    trainer.train(10)
    held = trainer._evaluation_request()
    trainer.train(21)
    state = trainer.state_dict()
    trainer.resumed_evaluation = held
    runner = EvaluationRunner(trainer, False, None)
    runner.submit(trainer.resumed_evaluation)
    assert trainer.history[-1]["episode"] == held["request"]["episode"] < trainer.episodes
    after = trainer.state_dict()
    for s in (state, after):
        for key in (
            "timings",
            "history",
            "subgoal_table",
            "best",
            "last_trajectory",
            "pending_evaluation",
        ):
            s.pop(key)
    assert same(after, state)


def test_training_interrupted_with_an_evaluation_in_flight_keeps_it(monkeypatch) -> None:
    """Ctrl-C (or an error) while an evaluation is in flight: the trainer holds it
    (``resumed_evaluation``, also in its checkpoints), and the process has ended."""
    monkeypatch.setattr(navigation, "cores_for", lambda *_: True)
    trainer = _trainer("ddqn", True)
    steps = {"n": 0}
    step = trainer._train_step

    def interrupted() -> None:
        steps["n"] += 1
        if steps["n"] == 3:
            raise KeyboardInterrupt
        step()

    trainer._train_step = interrupted
    with pytest.raises(KeyboardInterrupt):
        trainer.train()
    assert trainer.resumed_evaluation is not None
    assert trainer.state_dict()["pending_evaluation"] is trainer.resumed_evaluation
    assert multiprocessing.active_children() == []


def test_the_evaluation_process_runs_at_a_lower_priority() -> None:
    """The forked evaluator's niceness is the trainer's plus ``EVALUATION_NICE``; a worker's
    niceness outside 0..19 is refused before it forks."""
    from navhrl.trainers.background_evaluation import EVALUATION_NICE
    from navhrl.trainers.forked_worker import ForkedWorker

    trainer = _trainer("ddqn", True)
    trainer._evaluation_result = lambda request: {"niceness": os.nice(0)}  # the copy's
    runner = EvaluationRunner(trainer, True, None)
    try:
        runner._worker.send({"any": 1})
        assert runner._worker.receive() == {"niceness": min(19, os.nice(0) + EVALUATION_NICE)}
    finally:
        runner.close()
    with pytest.raises(ValueError, match="nice must be in 0..19, got 20"):
        ForkedWorker(lambda message: message, "a worker", nice=20)
