"""The checkpoint state of a :class:`navhrl.trainers.navigation.NavigationTrainer`.

Everything needed to continue a run exactly where it stopped: networks, target networks,
optimisers, epsilon and counters (each level's :class:`DoubleDQN` state), the in-flight options,
repeated moves, last moves and recent steps of every robot, the env's poses and generator, the
current observation, the learned target node, the best validated policy, the records (learning
curve, Table 1, the last trajectory, the training returns, timings) and the global random
generators. The replay memories are saved beside it by the learners; :class:`TrainerCheckpoints`
writes both as one verified checkpoint folder and restores it.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Self

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from navhrl.state_io import load_tree, save_tree

__all__ = [
    "AGENT_KEYS",
    "CHAIN_KEYS",
    "OBS_KEYS",
    "RECORD_KEYS",
    "TrainerCheckpoints",
    "load_trainer_state",
    "select_obs",
    "trainer_state",
]

log = logging.getLogger(__name__)

#: what the agent reads of an observation: the place cells, their node, the collision flag
AGENT_KEYS = ("place_cells", "pc_node", "collided")
#: carried along for the records only (Figure 10's trajectory): never read by the agent
RECORD_KEYS = ("pose",)
#: carried along for the env chain only, where it has them (``agent.place_filter``'s belief):
#: never read by the agent
CHAIN_KEYS = ("place_belief",)
#: an observation as the trainer keeps it; a key of ``CHAIN_KEYS`` that the env lacks is skipped
OBS_KEYS = AGENT_KEYS + RECORD_KEYS + CHAIN_KEYS


def select_obs(td: TensorDictBase) -> TensorDictBase:
    """``td``'s observation as the trainer keeps it: every agent and record key (an error if one
    is missing) and the ``CHAIN_KEYS`` it has."""
    return td.select(*AGENT_KEYS, *RECORD_KEYS, *(k for k in CHAIN_KEYS if k in td))


def base_env(env: EnvBase) -> EnvBase:
    """The env under a ``TransformedEnv`` (the env itself otherwise)."""
    return getattr(env, "base_env", env)


def _agent(trainer: TrainerCheckpoints) -> dict[str, Any]:
    return {
        "kind": str(trainer.cfg.kind),
        "envs": trainer.cfg.envs,
        "n_cells": trainer.n_cells,
        "n_nodes": trainer.n_nodes,
    }


def _state_or_none(part) -> Any:
    return None if part is None else part.state_dict()


def _pending_evaluation(t: TrainerCheckpoints) -> dict[str, Any] | None:
    """The evaluation in flight (its request and the row's statistics taken with it)."""
    runner = getattr(t, "_evaluations", None)
    pending = None if runner is None else runner.in_flight
    return pending if pending is not None else t.resumed_evaluation


def trainer_state(t: TrainerCheckpoints) -> dict[str, Any]:
    """The trainer's state as a tree of tensors, numbers, strings, lists and dicts."""
    obs = None if t._obs is None else select_obs(t._obs).to_dict()
    return {
        "agent": _agent(t),
        "low": t.low.state_dict(),
        "high": _state_or_none(t.high),
        "tracker": t.tracker.state_dict(),
        "env": base_env(t.env).get_state(),
        "obs": obs,
        "ep_return": t._ep_return,
        "ep_length": t._ep_length,
        "counters": {
            "episodes": t.episodes,
            "env_steps": t.env_steps,
            "next_eval": t.next_eval,
            "next_checkpoint": t.next_checkpoint,
        },
        "options": dict(t._options),
        "episodes_ended": dict(t._episodes_ended),
        "recent": _state_or_none(t.recent),
        "goal_visits": t.goal_visits.clone(),
        "repeat": _state_or_none(t.repeat),
        "moves": _state_or_none(t.moves),
        "best": t.best.state_dict() if t.validation_env is not None else None,
        "history": t.history,
        "pending_evaluation": _pending_evaluation(t),
        "subgoal_table": t.subgoal_table,
        "last_trajectory": t.last_trajectory,
        "train_returns": t.train_returns,
        "timings": dict(t.timings),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if t.device.type == "cuda" else None,
        "global_rng_seeded": t._global_rng_seeded,
    }


def load_trainer_state(t: TrainerCheckpoints, state: dict[str, Any]) -> None:
    """Restore :func:`trainer_state`'s tree into ``t`` (an agent of the same kind, robots,
    cells and nodes; a part that ``t`` uses but the checkpoint lacks is an error naming it)."""
    mine = _agent(t)
    if dict(state["agent"]) != mine:
        raise ValueError(
            f"the checkpoint is of another agent ({dict(state['agent'])}) than this one "
            f"({mine}): use another run folder or agent.resume=false"
        )
    t.low.load_state_dict(state["low"])
    if t.hierarchical:
        t.high.load_state_dict(state["high"])
    _load_robots(t, state)
    _load_records(t, state)
    torch.set_rng_state(state["torch_rng"])
    if state.get("cuda_rng") is not None:
        torch.cuda.set_rng_state_all(list(state["cuda_rng"]))
    t._global_rng_seeded = bool(state["global_rng_seeded"])


def _load_part(part, state: dict[str, Any], key: str, what: str, setting: str) -> None:
    """Load ``part`` (per-robot state, ``None``: not used) from ``state[key]``."""
    if part is None:
        return
    if state.get(key) is None:
        raise ValueError(
            f"the checkpoint has no {what} but agent.{setting}: use another run folder or "
            "agent.resume=false"
        )
    part.load_state_dict(state[key])


def _load_robots(t: TrainerCheckpoints, state: dict[str, Any]) -> None:
    """The per-robot state: options, env poses, observation, episode sums, recent steps,
    repeated and last moves, and the learned target node."""
    t.tracker.load_state_dict(state["tracker"])
    base_env(t.env).set_state(state["env"])
    t._obs = None
    if state["obs"] is not None:
        obs = state["obs"]
        t._obs = TensorDict(
            {k: obs[k] for k in OBS_KEYS if k in obs}, batch_size=[t.cfg.envs], device=t.device
        )
    t._ep_return = state["ep_return"].to(t.device)
    t._ep_length = state["ep_length"].to(t.device)
    if t.recent is not None and state.get("recent") is not None:
        t.recent.load_state_dict(state["recent"], t.device)
    if "goal_visits" in state:  # checkpoints before the learned target node have none
        t.goal_visits = state["goal_visits"].long().cpu().clone()
    repeat = f"action_repeat = {t.action_repeat}"
    _load_part(t.repeat, state, "repeat", "repeated actions", repeat)
    _load_part(t.moves, state, "moves", "last moves", "no_reverse = true")


def _load_records(t: TrainerCheckpoints, state: dict[str, Any]) -> None:
    """Counters, the best validated policy and the records."""
    c = state["counters"]
    t.episodes, t.env_steps = int(c["episodes"]), int(c["env_steps"])
    t.next_eval, t.next_checkpoint = int(c["next_eval"]), int(c["next_checkpoint"])
    if t.validation_env is not None:
        _load_part(t.best, state, "best", "validated policy", "validation_episodes > 0")
    if "options" in state:  # checkpoints before the option statistics have none
        t._options = {k: int(v) for k, v in state["options"].items()}
    if "episodes_ended" in state:  # nor those before the training success rate
        t._episodes_ended = {k: int(v) for k, v in state["episodes_ended"].items()}
    t.history = [dict(r) for r in state["history"]]
    t.resumed_evaluation = state.get("pending_evaluation")  # None before background evaluations
    t.subgoal_table = [dict(r) for r in state["subgoal_table"]]
    t.last_trajectory = {k: list(v) for k, v in state["last_trajectory"].items()}
    t.train_returns = list(state["train_returns"])
    t.timings = dict(state["timings"])


class TrainerCheckpoints:
    """Checkpoints of a :class:`navhrl.trainers.navigation.NavigationTrainer` (mixed into it):
    its state (:func:`trainer_state`) and replay memories, written and verified as a folder."""

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue the run (:func:`trainer_state`); the
        replay memories are saved beside it (:meth:`save`)."""
        return trainer_state(self)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_trainer_state(self, state)

    def save(self, folder: str | Path, keep: int = 2) -> Path:
        """Write a checkpoint ``folder/ep-<episodes>/`` (state + replay memories, each file's
        size and digest in its manifest), then point ``folder/latest.json`` at it; older
        checkpoints beyond ``keep`` are removed (:func:`navhrl.checkpoints.write_checkpoint`)."""
        from navhrl.checkpoints import STATE, write_checkpoint

        self.check_learners()
        start = time.perf_counter()

        def write(path: Path) -> None:
            self.low.save_buffer(path / "buffer_low.safetensors")
            if self.hierarchical:
                self.high.save_buffer(path / "buffer_high.safetensors")
            save_tree(path / STATE, self.state_dict())

        path = write_checkpoint(folder, self.episodes, write, keep)
        self.timings["checkpoint"] += time.perf_counter() - start
        return path

    def load(self, path: str | Path) -> Self:
        """Restore a checkpoint folder written by :meth:`save`, every file verified first."""
        from navhrl.checkpoints import STATE, verify_checkpoint

        path = verify_checkpoint(path)
        self.load_state_dict(load_tree(path / STATE))
        self._learners_lost = False
        self.low.load_buffer(path / "buffer_low.safetensors")
        if self.hierarchical:
            self.high.load_buffer(path / "buffer_high.safetensors")
        log.info("resumed from %s (%d episodes)", path, self.episodes)
        return self
