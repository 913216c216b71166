"""Learning beside acting: the replay updates in a forked process, one env step behind.

Each iteration of the training loop acts (both levels' policies, the env, the chain) and then
learns (each level stores the step's transitions, draws the mini-batches its update credit
buys and runs its updates on them). With ``agent.pipelined_learning`` the trainer still stores
and draws (the replay memories, their sampling generators, the input noise and the credit stay
its own), and a forked copy of the two learners' networks and optimisers
(:class:`LearnerProcess`) runs the updates while the trainer acts on the next step, so the two
halves of the loop run on two cores. The trainer then acts with the weights that the updates of
two steps before produced (one step staler than the inline loop: an actor-learner split in
lockstep, as in Ape-X without its asynchrony). The pipeline is drained at every evaluation and
every ``checkpoint_every`` episodes, points that depend on the episode count alone, and the
trainer's learners get the forked ones' networks, optimisers and update counters at
checkpoints: a seeded run is reproducible and resumes exactly, but it is not the inline loop's
run. Only the trainer writes to the replay memories (a TorchRL ``LazyTensorStorage`` keeps its
length in memory that a fork shares).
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

#: what the learner process holds of a learner's state (the rest is the trainer's own)
_LEARNED = ("loss", "optim", "target_counter", "updates", "last_loss")


def _learn_step(learners: dict[str, DoubleDQN], message: Any) -> dict[str, Any]:
    """The child's answer: the learners' networks, optimisers and update counters
    (``"state"``), or the updates on a step's drawn mini-batches (per level ``samples`` as a
    tree, ``due``) with the new weights."""
    if message == "state":
        states = {k: x.state_dict() for k, x in learners.items()}
        return {k: {key: state[key] for key in _LEARNED} for k, state in states.items()}
    for name, drawn in message.items():
        tree = drawn["samples"]
        samples = TensorDict(tree["data"], batch_size=[int(tree["n"])])
        learners[name].learn_from(samples, int(drawn["due"]))
    return {
        k: {"weights": x.qnet.state_dict(), "last_loss": x.last_loss, "updates": x.updates}
        for k, x in learners.items()
    }


class LearnerProcess:
    """The trainer's learners' networks and optimisers in a forked process: :meth:`step` sends a
    step's drawn mini-batches and applies the previous step's weights; :meth:`drain` waits for
    the step in flight; :meth:`fetch_state` gives the trainer's learners the forked ones'
    networks, optimisers and update counters."""

    def __init__(self, learners: dict[str, DoubleDQN]) -> None:
        self.learners = learners
        self._worker = ForkedWorker(
            lambda message: _learn_step(learners, message), "the learner process"
        )

    def step(self, drawn: dict[str, tuple[TensorDictBase, int]]) -> None:
        """Apply the reply to the step in flight, then send this step's mini-batches (per
        level ``(samples, due)``; none: nothing is sent): the trainer acts next with the
        weights of the step before this one."""
        self.drain()
        if drawn:
            self._worker.send({
                name: {"samples": {"data": samples.to_dict(), "n": int(samples.shape[0])},
                       "due": due}
                for name, (samples, due) in drawn.items()
            })  # fmt: skip

    def drain(self) -> None:
        """Wait for the step in flight and load its weights into the acting networks."""
        if not self._worker.busy:
            return
        for name, part in self._worker.receive().items():
            learner = self.learners[name]
            learner.qnet.load_state_dict(part["weights"])
            learner.last_loss = float(part["last_loss"])
            learner.updates = int(part["updates"])

    def fetch_state(self) -> None:
        """:meth:`drain`, then load the forked learners' networks (online and target),
        optimisers and update counters into the trainer's (the replay memories, the credit,
        the input noise's generator and the epsilon schedules are the trainer's own)."""
        self.drain()
        self._worker.send("state")
        for name, part in self._worker.receive().items():
            learner = self.learners[name]
            learner.load_state_dict({**learner.state_dict(), **part})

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
        transitions, ``extend``'s keyword arguments, whether it learns): here, or its drawn
        mini-batches go to the :class:`LearnerProcess`."""
        learners = self._learners()
        for name, part in parts.items():
            learners[name].extend(part["transitions"], **part["extend"])
        if self._learner_process is None:
            for name, part in parts.items():
                if part["learn"]:
                    learners[name].learn()
            return
        drawn = {name: learners[name].draw() for name, part in parts.items() if part["learn"]}
        self._learner_process.step({k: d for k, d in drawn.items() if d is not None})

    @contextlib.contextmanager
    def _learning_beside_acting(self) -> Iterator[None]:
        """With ``pipelined_learning``, the learners' updates in a forked process for the
        duration; at the end the trainer's learners get their networks and optimisers. After
        an error or Ctrl-C the trainer's learners are behind its acting networks:
        :meth:`check_learners` then refuses to save or train (the last checkpoint is the run's
        state)."""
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
        (``whole_state``: the networks, optimisers and counters fetched): the same points in
        every run of a seed."""
        if self._learner_process is None:
            return
        if whole_state:
            self._learner_process.fetch_state()
        else:
            self._learner_process.drain()
