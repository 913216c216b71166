"""One level of the agent: a Double-DQN learner built from TorchRL parts (Section 4.3, Eq. 6-7).

:class:`DoubleDQN` bundles, for one Q-network:

* the greedy policy ``QValueActor`` and the epsilon-greedy policy (``EGreedyModule``, linear
  annealing from ``eps_init`` to ``eps_end`` over ``eps_anneal`` calls of :meth:`anneal`: the
  trainer calls it once per finished training episode);
* ``DQNLoss(double_dqn=True, delay_value=True)`` with a TD(0) value estimator of discount
  ``gamma``: the online network picks ``argmax_a' Q(s', a'; theta)``, the target network
  evaluates it, ``y = r + gamma^n * (1 - terminated) * Q(s', a*; theta^-)``;
* the target copied every ``target_update + 1`` optimiser steps (``HardUpdate``; where TorchRL
  0.14's ``HardUpdate(target_update)`` copied), Adam, and a ``TensorDictReplayBuffer`` over a
  ``LazyTensorStorage`` with its own generator.

Options (the high level, Eq. 4/6): a transition that took ``M`` low-level steps carries
``steps_to_next_obs = M``. TorchRL's ``TD0Estimator.value_estimate`` reads that key and discounts
the bootstrap by ``gamma ** steps_to_next_obs`` per sample (the hook the ``MultiStep`` transform
uses), so the option target is ``R + gamma^M * Q(s_M, g*; theta^-)`` with no custom estimator.
Transitions without the key are discounted by ``gamma`` (``n = 1``, the low level).

Training does not run ``DQNLoss``'s forward: :meth:`DoubleDQN.td_loss` computes the same loss
(:func:`navhrl.losses.double_dqn_loss`) from the sampled tensors with the same online and target
parameters (a target module is bound to the loss's ``target_value_network_params``, which
``HardUpdate`` copies into in place), without the per-call TensorDict work that costs
``DQNLoss`` about 5x the arithmetic on a CPU (tests check both give the same loss and
gradients).

Updates follow a replay ratio: every stored transition adds ``updates_per_transition`` to an
update credit and :meth:`learn` runs one optimiser step (one mini-batch of ``batch_size``) per
whole credit. ``updates_per_transition = 1`` with ``batch_size = 32`` is Algorithm 1 (one update
after every stored transition); batched envs may use fewer but larger updates.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from navhrl.config import AgentConfig, LevelConfig
from navhrl.losses import DISTANCES, double_dqn_loss, replayed_batch, replayed_loss
from navhrl.modules.qnets import QNet
from navhrl.trainers.replay_memory import ReplayMemory

__all__ = ["DoubleDQN", "input_noise", "learner_for"]

log = logging.getLogger(__name__)


class DoubleDQN(ReplayMemory):
    """Double-DQN learner of one level (or of the flat baseline).

    Args:
        qnet: maps the tensors under ``in_keys`` to Q-values ``[..., n_actions]``.
        in_keys: observation keys fed to ``qnet`` (``["place_cells"]`` or
            ``["place_cells", "subgoal"]``).
        n_actions: number of discrete actions (subgoals for the high level, 8 compass moves).
        lr: Adam learning rate (paper: 5e-4 high, 1e-4 low).
        gamma: discount (paper: 0.99).
        buffer_size: replay memory capacity (paper: 3000 high, 8000 low).
        batch_size: mini-batch size (paper: 32).
        target_update: ``C``: the target network is copied every ``C + 1`` optimiser steps.
        eps_init, eps_end, eps_anneal: epsilon-greedy schedule (paper: 1 -> 0.1).
        updates_per_transition: replay ratio (Algorithm 1: 1).
        warmup: transitions in memory before learning starts (default: ``batch_size``).
        loss_function: ``"l2"`` (the squared TD error of Eq. 6-7) or ``"smooth_l1"``.
        max_grad_norm: clip the gradient norm (``None``: no clipping, as in the paper).
        device: device of the network and the replay memory.
        seed: seed of the replay memory's sampling generator.
        action_mask_key: a boolean key ``[..., n_actions]`` (True = allowed) read when acting
            (greedy and random choices) and in the Double-DQN target (the online network's
            ``argmax_a'`` at ``s'`` only over the actions allowed in ``s'``); ``None``: all
            actions always allowed.
        input_noise: per observation key, the standard deviations ``[D]`` of Gaussian noise
            added to that key of every replayed transition, at ``s`` and ``s'`` independently
            (data augmentation: the policy learns to ignore differences of that size); drawn
            from a generator of its own, seeded with ``seed + 1``. ``None``: no noise.
    """

    def __init__(
        self,
        qnet: nn.Module,
        in_keys: Sequence[str],
        n_actions: int,
        *,
        lr: float,
        gamma: float = 0.99,
        buffer_size: int = 8000,
        batch_size: int = 32,
        target_update: int = 1000,
        eps_init: float = 1.0,
        eps_end: float = 0.1,
        eps_anneal: int = 1000,
        updates_per_transition: float = 1.0,
        warmup: int | None = None,
        loss_function: str = "l2",
        max_grad_norm: float | None = None,
        device: torch.device | str = "cpu",
        seed: int = 0,
        action_mask_key: str | None = None,
        input_noise: Mapping[str, torch.Tensor] | None = None,
    ) -> None:
        _check_settings(gamma, updates_per_transition, loss_function, eps_anneal, batch_size,
                        buffer_size)  # fmt: skip
        self.device = torch.device(device)
        self.n_actions = int(n_actions)
        self.in_keys = list(in_keys)
        self.action_mask_key = action_mask_key
        self.act_keys = self.in_keys + ([action_mask_key] if action_mask_key else [])
        self.qnet = qnet.to(self.device)
        self._build_policy(eps_init, eps_end, int(eps_anneal))
        self._build_loss(loss_function, gamma, lr, int(target_update))
        self.batch_size = int(batch_size)
        self.buffer = self._new_buffer(
            int(buffer_size), torch.Generator(device=self.device).manual_seed(int(seed))
        )
        unknown = sorted(set(input_noise or {}) - set(self.in_keys))
        if unknown:
            raise ValueError(f"input_noise keys {unknown} are not in in_keys {self.in_keys}")
        self.input_noise = {
            k: torch.as_tensor(v, dtype=torch.float32, device=self.device)
            for k, v in (input_noise or {}).items()
        }
        self.noise_rng = torch.Generator(device=self.device).manual_seed(int(seed) + 1)
        self.updates_per_transition = float(updates_per_transition)
        self.warmup = int(batch_size if warmup is None else warmup)
        self.max_grad_norm = max_grad_norm
        #: compute a sample's input features once per :meth:`learn` (a ``QNet`` only); False:
        #: every mini-batch through :meth:`update` (the same updates, slower)
        self.replayed_features = (
            isinstance(self.qnet, QNet) and type(self.qnet).forward is QNet.forward
        )
        self.credit = 0.0
        self.updates = 0
        self.transitions = 0
        self.last_loss = float("nan")

    def _build_policy(self, eps_init: float, eps_end: float, eps_anneal: int) -> None:
        """The greedy ``QValueActor`` and the epsilon-greedy policy (with ``EGreedyModule``)."""
        mask = self.action_mask_key
        self.spec = Categorical(self.n_actions, device=self.device)
        self.actor = QValueActor(
            self.qnet, in_keys=self.in_keys, spec=self.spec, action_mask_key=mask
        )
        self.egreedy = EGreedyModule(
            self.spec,
            eps_init=eps_init,
            eps_end=eps_end,
            annealing_num_steps=eps_anneal,
            action_mask_key=mask,
        ).to(self.device)
        self.policy = TensorDictSequential(self.actor, self.egreedy)

    def _build_loss(self, loss_function: str, gamma: float, lr: float, target_update: int) -> None:
        """``DQNLoss`` (its online and target parameters), the target network as a plain module
        on the loss's target parameters, Adam, and the hard target update every
        ``target_update`` steps."""
        self.loss = DQNLoss(
            self.actor,
            loss_function=loss_function,
            delay_value=True,
            double_dqn=True,
            action_space=self.spec,
        )
        self.loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        self.gamma = float(gamma)
        self.distance = loss_function
        target_actor = copy.deepcopy(self.actor)
        self.loss.target_value_network_params.to_module(target_actor)
        self.target_qnet = target_actor.module[0].module
        self.online_params = [p for p in self.qnet.parameters() if p.requires_grad]
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=lr, foreach=True)
        #: optimiser steps from one target copy to the next
        self.target_period = target_update + 1
        self.target = HardUpdate(self.loss, value_network_update_interval=self.target_period)

    # ---------------------------------------------------------------- acting
    @property
    def epsilon(self) -> float:
        return float(self.egreedy.eps)

    def anneal(self, n: int = 1) -> None:
        """Advance the epsilon schedule by ``n`` (finished training episodes)."""
        if n > 0:
            self.egreedy.step(int(n))

    @torch.no_grad()
    def act(self, td: TensorDictBase, explore: bool) -> torch.Tensor:
        """Actions ``[B]`` for a batch of observations: epsilon-greedy or greedy (``argmax Q``
        over the allowed actions). The same actions, from the same random draws, as
        :attr:`policy` (``QValueActor`` then ``EGreedyModule``) and :attr:`actor`, computed on
        the tensors without their TensorDict round trips (tested equal)."""
        q = self.qnet(*(td.get(k) for k in self.in_keys))
        mask = td.get(self.action_mask_key) if self.action_mask_key else None
        if mask is not None:
            q = torch.where(mask, q, torch.finfo(q.dtype).min)
        action = q.argmax(-1)
        if not explore:
            return action
        eps = self.egreedy.eps
        explored = torch.rand(action.shape, device=eps.device) < eps
        if mask is None:
            random = torch.randint(0, self.n_actions, action.shape, device=self.device)
        else:
            flat = mask.reshape(-1, self.n_actions).float()
            random = torch.multinomial(flat, 1).reshape(action.shape)
        return torch.where(explored, random, action)

    # ---------------------------------------------------------------- learning
    def extend(
        self, transitions: TensorDictBase, credit: bool = True, credited: int | None = None
    ) -> None:
        """Store transitions (``[n]``: ``in_keys``, ``action``, ``("next", in_keys | reward |
        done | terminated)``, optionally ``steps_to_next_obs``); with ``credit`` (and once the
        memory holds ``warmup`` transitions) they also earn updates for :meth:`learn`: all of
        them, or the first ``credited`` (e.g. a step's own transitions, not their relabeled
        copies)."""
        n = transitions.shape[0]
        if n == 0:
            return
        self.buffer.extend(transitions.to(self.device))
        self.transitions += n
        earning = n if credited is None else min(int(credited), n)
        # warm once the earning transitions are in (as if the rest were stored after them)
        if credit and len(self.buffer) - (n - earning) >= self.warmup:
            self.credit += self.updates_per_transition * earning

    def td_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """:func:`navhrl.losses.double_dqn_loss` of ``batch`` with this learner's online and
        target networks: what :meth:`update` minimises (equal to ``self.loss(batch)["loss"]``)."""
        return double_dqn_loss(
            self.qnet, self.target_qnet, batch, self.in_keys, self.gamma, self.distance,
            self.action_mask_key,
        )  # fmt: skip

    def update(self, batch: TensorDictBase) -> float:
        """One optimiser step on ``batch``; returns the loss."""
        return float(self._step(self.td_loss(batch)))

    def _step(self, loss: torch.Tensor) -> torch.Tensor:
        """Backward, clip, Adam step and the target's update counter; returns the loss
        (detached)."""
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.online_params, self.max_grad_norm, foreach=True)
        self.optim.step()
        self.target.step()
        self.updates += 1
        return loss.detach()

    def learn(self) -> int:
        """Spend the whole update credit: one mini-batch update per unit (:meth:`draw`, then
        :meth:`learn_from`). Returns the count."""
        drawn = self.draw()
        if drawn is None:
            return 0
        self.learn_from(*drawn)
        return drawn[1]

    def draw(self) -> tuple[TensorDictBase, int] | None:
        """The mini-batches the update credit buys, all drawn in one call (uniformly with
        replacement, as one call per batch would), with :attr:`input_noise`: ``(samples,
        due)``, ``due`` batches of ``batch_size`` rows; the credit is spent. ``None`` if it
        buys no update."""
        due = int(self.credit)
        if due < 1:
            return None
        samples = self._with_noise(self.buffer.sample(due * self.batch_size))
        self.credit -= due
        return samples, due

    def learn_from(self, samples: TensorDictBase, due: int) -> None:
        """``due`` updates on :meth:`draw`'s mini-batches, in order.

        With :attr:`replayed_features` (a :class:`~navhrl.modules.qnets.QNet`) the sample's
        input features are computed once and the target network's Q-values once per run of
        updates between two target copies; each update then costs the MLP's passes alone (the
        same updates to the bit as :meth:`update` on each mini-batch, tested)."""
        if self.replayed_features:
            self._learn_replayed(samples, due)
            return
        for i in range(due):
            batch = samples[i * self.batch_size : (i + 1) * self.batch_size]
            self.last_loss = self.update(batch)

    def _learn_replayed(self, samples: TensorDictBase, due: int) -> None:
        """``due`` updates on the mini-batches of ``samples``, in order, through
        :func:`~navhrl.losses.replayed_loss`."""
        size = self.batch_size
        replayed = replayed_batch(
            self.qnet.features, samples, self.in_keys, self.gamma, self.action_mask_key
        )
        following = [samples.get(("next", key)) for key in self.in_keys]
        done, loss = 0, None
        while done < due:
            # HardUpdate copies on the step that finds its counter at period - 1
            run = min(due - done, self.target_period - self.target.counter)
            rows = slice(done * size, (done + run) * size)
            with torch.no_grad():
                target_values = self.target_qnet(*(x[rows] for x in following))
            for i in range(run):
                batch = replayed.rows((done + i) * size, (done + i + 1) * size)
                values = target_values[i * size : (i + 1) * size]
                loss = self._step(replayed_loss(self.qnet.net, batch, values, self.distance))
            done += run
        self.last_loss = float(loss)

    def _with_noise(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch`` with :attr:`input_noise` added to its observations at ``s`` and ``s'``."""
        for key, std in self.input_noise.items():
            for k in (key, ("next", key)):
                x = batch.get(k)
                noise = torch.randn(x.shape, generator=self.noise_rng, device=x.device)
                batch.set(k, x + noise.to(x.dtype) * std)
        return batch

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Networks (online + target), optimiser, epsilon, counters (not the replay memory: see
        :meth:`save_buffer`)."""
        return {
            "loss": self.loss.state_dict(),
            "optim": self.optim.state_dict(),
            "egreedy": self.egreedy.state_dict(),
            "target_counter": self.target.counter,
            "credit": self.credit,
            "updates": self.updates,
            "transitions": self.transitions,
            "last_loss": self.last_loss,
            "noise_rng": self.noise_rng.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        self.egreedy.load_state_dict(state["egreedy"])
        counter, last = int(state["target_counter"]), self.target_period - 1
        if not 0 <= counter <= last:
            raise ValueError(
                f"the checkpoint's target-copy counter is {counter}, outside 0..{last} "
                "(target_update): it was written with another target_update"
            )
        self.target.counter = counter
        self.credit = float(state["credit"])
        self.updates = int(state["updates"])
        self.transitions = int(state["transitions"])
        self.last_loss = float(state["last_loss"])
        if "noise_rng" in state:  # checkpoints written before input noise existed have none
            self.noise_rng.set_state(state["noise_rng"])


def input_noise(
    cfg: AgentConfig, cell_stats: tuple[torch.Tensor, torch.Tensor] | None
) -> dict[str, torch.Tensor] | None:
    """The replayed place cells' noise std (``agent.input_noise`` x each cell's std); without
    ``cell_stats`` none, as without them the inputs are not standardised either."""
    if not cfg.input_noise:
        return None
    if cell_stats is None:
        log.warning("agent.input_noise=%s needs the place cells' std: no noise", cfg.input_noise)
        return None
    return {"place_cells": float(cfg.input_noise) * cell_stats[1].float()}


def learner_for(
    level: LevelConfig,
    net: torch.nn.Module,
    in_keys: list[str],
    n_actions: int,
    agent: AgentConfig,
    device: torch.device,
    seed: int,
    action_mask_key: str | None = None,
    noise: dict[str, torch.Tensor] | None = None,
) -> DoubleDQN:
    """The :class:`DoubleDQN` of one level (``level``: ``agent.high`` or ``agent.low``) with
    the agent's discount, loss and gradient clip; the level's ``update_scale`` scales its
    updates per transition and its target-copy interval ``C``."""
    return DoubleDQN(
        net,
        in_keys,
        n_actions,
        lr=level.lr,
        gamma=agent.gamma,
        buffer_size=level.buffer_size,
        batch_size=level.batch_size,
        target_update=max(1, round(level.target_update * level.update_scale)),
        eps_init=level.eps_init,
        eps_end=level.eps_end,
        eps_anneal=level.eps_anneal_episodes,
        updates_per_transition=level.updates_per_transition * level.update_scale,
        warmup=level.warmup,
        loss_function=agent.loss_function,
        max_grad_norm=agent.max_grad_norm,
        device=device,
        seed=seed,
        action_mask_key=action_mask_key,
        input_noise=noise,
    )


def _check_settings(
    gamma: float,
    updates_per_transition: float,
    loss_function: str,
    eps_anneal: int,
    batch_size: int,
    buffer_size: int,
) -> None:
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    if updates_per_transition < 0:
        raise ValueError(f"updates_per_transition must be >= 0, got {updates_per_transition}")
    if loss_function not in DISTANCES:
        raise ValueError(f"loss_function must be one of {sorted(DISTANCES)}, got {loss_function!r}")
    if eps_anneal < 1 or batch_size < 1 or buffer_size < batch_size:
        raise ValueError(
            f"need eps_anneal >= 1 and 1 <= batch_size <= buffer_size, got {eps_anneal}, "
            f"{batch_size}, {buffer_size}"
        )
