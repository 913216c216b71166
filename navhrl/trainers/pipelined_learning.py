"""Learning beside acting: the replay updates in a forked process, one env step behind.

Each iteration of the training loop acts (both levels' policies, the env, the chain) and then
learns (each level stores the step's transitions and runs its mini-batch updates). With
``agent.pipelined_learning`` a forked copy of the two learners (:class:`LearnerProcess`) stores
and learns while the trainer acts on the next step, so the two halves of the loop run on two
cores. The trainer then acts with the weights that the updates of two steps before produced
(one step staler than the inline loop: an actor-learner split in lockstep, as in Ape-X without
its asynchrony). The pipeline is drained at every evaluation and every ``checkpoint_every``
episodes, points that depend on the episode count alone, and the trainer's learners get the
forked ones' state at checkpoints: a seeded run is reproducible and resumes exactly, but it is
not the inline loop's run.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from tensordict import TensorDict, TensorDictBase

from navhrl.trainers.forked_worker import ForkedWorker
from navhrl.trainers.learner import DoubleDQN

__all__ = ["LearnerProcess", "PipelinedLearning"]

#: per level: ``transitions`` (a TensorDict), ``extend``'s keyword arguments, ``learn`` (bool)
Parts = dict[str, dict[str, Any]]


def _as_tree(td: TensorDictBase) -> dict[str, Any]:
    return {"data": td.to_dict(), "n": int(td.shape[0])}


def _learn_step(learners: dict[str, DoubleDQN], message: Any) -> dict[str, Any]:
    """The child's answer: the learners' whole state (``"state"``), or a step stored and
    learned, in the inline loop's order (both levels store, then both learn), with the new
    weights and counters."""
    if message == "state":
        return {
            k: {"state": x.state_dict(), "buffer": x.buffer_tree()} for k, x in learners.items()
        }
    for name, part in message.items():
        tree = part["transitions"]
        transitions = TensorDict(tree["data"], batch_size=[int(tree["n"])])
        learners[name].extend(transitions, **part["extend"])
    for name, part in message.items():
        if part["learn"]:
            learners[name].learn()
    return {
        k: {"weights": x.qnet.state_dict(), "last_loss": x.last_loss, "updates": x.updates,
            "credit": x.credit, "transitions": x.transitions}
        for k, x in learners.items()
    }  # fmt: skip


class LearnerProcess:
    """The trainer's learners in a forked process: :meth:`step` sends a step's transitions and
    applies the previous step's weights; :meth:`drain` waits for the step in flight;
    :meth:`fetch_state` gives the trainer's learners the forked ones' whole state."""

    def __init__(self, learners: dict[str, DoubleDQN]) -> None:
        self.learners = learners

        def own_buffers() -> None:  # TorchRL storages share their length across a fork
            for learner in learners.values():
                learner.own_buffer()

        self._worker = ForkedWorker(
            lambda message: _learn_step(learners, message), "the learner process", own_buffers
        )

    def step(self, parts: Parts) -> None:
        """Send a step after applying the reply to the one in flight: the trainer acts next
        with the weights of the step before this one."""
        self.drain()
        self._worker.send({k: {**p, "transitions": _as_tree(p["transitions"])}
                           for k, p in parts.items()})  # fmt: skip

    def drain(self) -> None:
        """Wait for the step in flight and load its weights into the acting networks."""
        if not self._worker.busy:
            return
        for name, part in self._worker.receive().items():
            learner = self.learners[name]
            learner.qnet.load_state_dict(part["weights"])
            learner.last_loss = float(part["last_loss"])
            learner.updates, learner.transitions = int(part["updates"]), int(part["transitions"])
            learner.credit = float(part["credit"])

    def fetch_state(self) -> None:
        """:meth:`drain`, then load the forked learners' networks, optimisers, counters and
        replay memories into the trainer's (their epsilon schedules stay the trainer's)."""
        self.drain()
        self._worker.send("state")
        for name, part in self._worker.receive().items():
            learner = self.learners[name]
            state = dict(part["state"])
            state["egreedy"] = learner.egreedy.state_dict()  # acting anneals it, not learning
            learner.load_state_dict(state)
            if part["buffer"] is not None:
                learner.restore_buffer_tree(part["buffer"], "the learner process")

    def close(self) -> None:
        self._worker.close()


class PipelinedLearning:
    """The learning half of :class:`navhrl.trainers.navigation.NavigationTrainer`'s step
    (mixed into it): here, or in a :class:`LearnerProcess` while the next step acts."""

    _learner_process: LearnerProcess | None

    def _learners(self) -> dict[str, DoubleDQN]:
        return {"low": self.low, "high": self.high} if self.hierarchical else {"low": self.low}

    def _learn(self, parts: Parts) -> None:
        """Each level stores its transitions, then learns (``parts``: per level the
        transitions, ``extend``'s keyword arguments, whether it learns)."""
        if self._learner_process is not None:
            self._learner_process.step(parts)
            return
        learners = self._learners()
        for name, part in parts.items():
            learners[name].extend(part["transitions"], **part["extend"])
        for name, part in parts.items():
            if part["learn"]:
                learners[name].learn()

    @contextlib.contextmanager
    def _learning_beside_acting(self) -> Iterator[None]:
        """With ``pipelined_learning``, the learners in a forked process for the duration; at
        the end the trainer's learners get their whole state. After an error or Ctrl-C the
        trainer's learners are behind its acting networks: :meth:`check_learners` then refuses
        to save or train (the last checkpoint is the run's state)."""
        if not self.cfg.pipelined_learning:
            yield
            return
        self.check_learners()
        self._learner_process = LearnerProcess(self._learners())
        try:
            yield
            self._learner_process.fetch_state()
        except BaseException:
            self._learners_lost = True
            raise
        finally:
            self._learner_process.close()
            self._learner_process = None

    def check_learners(self) -> None:
        """Raise if a pipelined :meth:`train` was interrupted (the learners' state is lost)."""
        if getattr(self, "_learners_lost", False):
            raise RuntimeError(
                "training with agent.pipelined_learning was interrupted: this trainer's "
                "learners are behind its networks; load the last checkpoint to continue"
            )

    def _settle_learning(self, whole_state: bool = False) -> None:
        """Before an evaluation (the step in flight applied) or at a checkpoint
        (``whole_state``: the learners' whole state fetched): the same points in every run of a
        seed."""
        if self._learner_process is None:
            return
        if whole_state:
            self._learner_process.fetch_state()
        else:
            self._learner_process.drain()
