"""The training-time greedy evaluations run beside training, in a second process.

An evaluation (:class:`navhrl.trainers.greedy_evaluation.GreedyEvaluation`) reads the policy's
weights, the learned target node and the episode count, steps envs of its own from seeded
starts, and changes nothing that training reads. So a copy of the trainer forked when training
starts (:class:`~navhrl.trainers.forked_worker.ForkedWorker`) can run it from a snapshot of that
state while the trainer goes on training: its figures are the ones the trainer would have
computed itself at that episode (tested equal, at one torch thread per process), and the
learning curve, the kept policy and every run resumed from a checkpoint are those of the inline
evaluations. On a 2-core machine the evaluations (about a fifth of a paper-scale run) then cost
the training loop almost nothing. The evaluation process runs at a lower scheduling priority
(:data:`EVALUATION_NICE`): where the trainer uses both cores (``agent.pipelined_learning``) it
evaluates in the time that the trainer's processes wait for each other.

At most one evaluation is in flight: the next one waits for it. A checkpoint written while one
is in flight holds its request instead of its row (the checkpoint differs, the run resumed from
it does not): the resumed run evaluates that request first. Evaluations run inline when the
trainer is on a GPU, when the platform cannot fork, or when the trainer's torch threads leave no
core for a second process of as many threads (``threads=1`` on a 2-core machine leaves one).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from navhrl.trainers.forked_worker import ForkedWorker

__all__ = ["EvaluationRunner"]

log = logging.getLogger(__name__)

#: niceness added to the evaluation process (its figures do not depend on when it runs)
EVALUATION_NICE = 10

#: ``on_eval(row)``: called with each learning-curve row once it is recorded
OnEval = Callable[[dict[str, Any]], None]


class EvaluationRunner:
    """Starts the trainer's evaluations and records them in order (:meth:`start`,
    :meth:`collect`), inline or in a forked process (``background``)."""

    def __init__(self, trainer, background: bool, on_eval: OnEval | None, bar=None) -> None:
        self.trainer, self.on_eval, self.bar = trainer, on_eval, bar
        #: whether the evaluations run in a forked process
        self.background = bool(background)
        #: the evaluation in flight (its request and the statistics taken with it), or None
        self.in_flight: dict[str, Any] | None = None
        self._worker = None
        if self.background:
            evaluate = lambda request: trainer._evaluation_result(request)  # noqa: E731
            self._worker = ForkedWorker(evaluate, "the evaluation process", nice=EVALUATION_NICE)

    def start(self) -> None:
        """Evaluate the trainer's current policy (:meth:`submit`)."""
        self.collect(wait=True)
        self.submit(self.trainer._evaluation_request())

    def submit(self, evaluation: dict[str, Any]) -> None:
        """Evaluate ``evaluation`` (``_evaluation_request()``'s, or one a checkpoint held),
        after the one in flight has been recorded: inline, recorded before this returns; in the
        background, recorded by a later :meth:`collect`."""
        self.collect(wait=True)
        if self._worker is None:
            result = self.trainer._evaluation_result(evaluation["request"])
            self.trainer._record_evaluation(evaluation, result, self.on_eval, self.bar)
            return
        self._worker.send(evaluation["request"])
        self.in_flight = evaluation

    def collect(self, wait: bool = False) -> None:
        """Record the evaluation in flight if it has finished (``wait``: once it has)."""
        if self.in_flight is None or not (wait or self._worker.ready()):
            return
        result = self._worker.receive()
        evaluation, self.in_flight = self.in_flight, None
        self.trainer._record_evaluation(evaluation, result, self.on_eval, self.bar)

    def close(self) -> None:
        """Stop the forked process; an evaluation still in flight goes back to the trainer
        (``resumed_evaluation``), to run first when training continues."""
        if self.in_flight is not None:
            self.trainer.resumed_evaluation = self.in_flight
            self.in_flight = None
        if self._worker is not None:
            self._worker.close()
            self._worker = None
