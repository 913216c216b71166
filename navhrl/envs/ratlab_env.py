"""``RatLabEnv``: the navigation task of Section 5.4.1 as a batched TorchRL environment.

Observations: ``pixels`` (the 40 x 320 RGB panorama, uint8, see :mod:`navhrl.envs.renderer`; left
out with ``pixels=False``, for a chain whose cells come from the pose-grid cache), ``pose`` (true
x, y, heading — for analysis and the pose-grid cache, never for the agent), ``at_target`` and
``collided``. Actions: the 8 compass moves of Figure 3a (:data:`COMPASS_NAMES`), each turning the
robot to that direction and moving it ``step_size`` (0.2). Rewards: ``goal_reward`` (+2) inside
``target_radius`` of the target and ``collision_reward`` (-1) on a collision, both terminating;
episodes are truncated after ``max_steps`` (1000). The hierarchical agent adds its own shaping
(subgoal rewards, the -0.05 per high-level state change) on top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from navhrl.envs.layouts import Layout
from navhrl.envs.motion import COMPASS_NAMES, compass_step
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World

__all__ = ["RatLabEnv"]


class RatLabEnv(EnvBase):
    """A batch of robots in one RatLab-style world.

    Args:
        world: a :class:`World`, a layout name (``"two_boxes"``) or :class:`Layout`.
        batch_size: number of robots ``B`` (int) or a batch shape ``[B]``.
        device: torch device for rendering and specs.
        seed: seed of the env's own ``torch.Generator`` (start poses).
        step_size: distance moved per action (Section 5.4.1: 0.2).
        body_radius: a move closer than this to a wall or obstacle is a collision.
        max_steps: episode length limit (Section 5.4.1: 1000).
        start_mode: ``"random"`` (training: random free pose) or ``"fixed"`` (the layout's start).
        target_radius: reaching the target means coming within this distance of it.
        goal_reward, collision_reward: extrinsic rewards (Section 5.4.1: +2, -1).
        camera: keyword arguments of :class:`PanoramaRenderer` (``camera_height``, ``width``, ...).
        renderer: a :class:`PanoramaRenderer` to share (instead of building one from ``camera``).
        pixels: render the panorama into every observation; ``False``: observations carry only
            ``pose``, ``at_target`` and ``collided`` (for
            :class:`navhrl.transforms.PoseCacheTransform`, which looks the cells up instead).
    """

    def __init__(
        self,
        world: World | Layout | str = "two_boxes",
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        seed: int | None = 0,
        step_size: float = 0.2,
        body_radius: float = 0.5,
        max_steps: int = 1000,
        start_mode: str = "random",
        target_radius: float = 2.0,
        goal_reward: float = 2.0,
        collision_reward: float = -1.0,
        camera: dict | None = None,
        renderer: PanoramaRenderer | None = None,
        pixels: bool = True,
    ) -> None:
        bs = [batch_size] if isinstance(batch_size, int) else list(batch_size)
        if len(bs) != 1 or bs[0] < 1:
            raise ValueError(f"batch_size must be a positive number of robots B, got {batch_size}")
        if start_mode not in ("random", "fixed"):
            raise ValueError(f"start_mode must be 'random' or 'fixed', got {start_mode!r}")
        if not 0 < step_size <= body_radius:
            raise ValueError(
                f"step_size must be in (0, body_radius={body_radius}] so that a step cannot jump "
                f"through a wall, got {step_size}"
            )
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        super().__init__(device=device, batch_size=torch.Size(bs))
        if not isinstance(world, World):
            world = World(world, device=self.device)
        elif world.device != self.device:
            world = world.to(self.device)
        self.world = world
        self.renderer = renderer or PanoramaRenderer(world, **(camera or {}))
        self.pixels = bool(pixels)
        self.step_size, self.body_radius = float(step_size), float(body_radius)
        self.max_steps, self.start_mode = int(max_steps), start_mode
        self.target_radius = float(target_radius)
        self.goal_reward, self.collision_reward = float(goal_reward), float(collision_reward)
        self.target = torch.tensor(world.layout.target, dtype=torch.float32, device=self.device)
        if world.clearance(self.target[None])[0] < body_radius:
            raise ValueError(f"target {world.layout.target} is not reachable (too close to a wall)")
        self._make_specs()
        self._pos = torch.zeros(*bs, 2, device=self.device)
        self._heading = torch.zeros(*bs, device=self.device)
        self._steps = torch.zeros(*bs, dtype=torch.long, device=self.device)
        self.rng = torch.Generator()
        self.set_seed(0 if seed is None else seed)

    def _make_specs(self) -> None:
        bs, dev = self.batch_size, self.device
        r = self.renderer
        image = Bounded(
            low=0, high=255, shape=(*bs, r.height, r.width, 3), dtype=torch.uint8, device=dev
        )
        self.observation_spec = Composite(
            **({"pixels": image} if self.pixels else {}),
            pose=Unbounded(shape=(*bs, 3), dtype=torch.float32, device=dev),
            at_target=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            collided=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            shape=bs,
            device=dev,
        )
        self.action_spec = Categorical(n=len(COMPASS_NAMES), shape=bs, device=dev)
        self.reward_spec = Unbounded(shape=(*bs, 1), device=dev)
        flag = Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=bs, device=dev
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator().manual_seed(int(seed if seed is not None else 0))

    def _sample_starts(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        heading = (torch.rand(n, generator=self.rng) * 2 - 1) * math.pi
        if self.start_mode == "fixed":
            pos = self.world.layout.start
            return torch.tensor([pos] * n, dtype=torch.float32), heading
        margin = max(self.body_radius, self.step_size) + 0.5
        pos = torch.empty(0, 2)
        while len(pos) < n:  # random free poses outside the target region
            cand = self.world.sample_free(n, margin, self.rng).cpu()
            far = (cand - self.target.cpu()).norm(dim=-1) > self.target_radius
            pos = torch.cat([pos, cand[far]])
        return pos[:n], heading

    def _observation(self, collided: torch.Tensor, moved: torch.Tensor | None = None) -> TensorDict:
        """The observation of the current poses; with ``moved`` (a partial step) only those
        robots' panoramas are rendered (the others are zeros: nobody reads them)."""
        pose = torch.cat([self._pos, self._heading[:, None]], -1)
        at_target = (self._pos - self.target).norm(dim=-1, keepdim=True) <= self.target_radius
        obs = TensorDict(
            pose=pose,
            at_target=at_target,
            collided=collided[:, None],
            batch_size=self.batch_size,
            device=self.device,
        )
        if self.pixels:
            obs["pixels"] = self._render(moved)
        return obs

    def _render(self, moved: torch.Tensor | None) -> torch.Tensor:
        if moved is None:
            pixels = self.renderer.render(self._pos, self._heading)
        else:
            r = self.renderer
            pixels = torch.zeros(
                *self.batch_size, r.height, r.width, 3, dtype=torch.uint8, device=self.device
            )
            if bool(moved.any()):
                pixels[moved] = r.render(self._pos[moved], self._heading[moved])
        return pixels

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        mask = mask.reshape(self.batch_size)
        n = int(mask.sum())
        if n:
            pos, heading = self._sample_starts(n)
            self._pos[mask] = pos.to(self.device)
            self._heading[mask] = heading.to(self.device)
            self._steps[mask] = 0
        collided = torch.zeros(self.batch_size, dtype=torch.bool, device=self.device)
        return self._observation(collided)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.shape != self.batch_size:
            raise ValueError(
                f"action must have shape {tuple(self.batch_size)} (one compass move per robot), "
                f"got {tuple(action.shape)}"
            )
        pos, heading, collided = compass_step(
            self.world, self._pos, action.to(self.device), self.step_size, self.body_radius
        )
        # a partial step (TorchRL's "_step" mask): the other robots stay where they are, unseen
        moved = tensordict.get("_step", None)
        if moved is not None:
            moved = moved.reshape(self.batch_size).to(self.device)
            pos = torch.where(moved[:, None], pos, self._pos)
            heading = torch.where(moved, heading, self._heading)
            collided = collided & moved
        self._pos, self._heading = pos, heading
        self._steps += 1 if moved is None else moved.long()
        obs = self._observation(collided, moved)
        at_target = obs["at_target"]
        if moved is not None:
            at_target = at_target & moved[:, None]
        reward = torch.zeros(*self.batch_size, 1, device=self.device)
        reward = torch.where(at_target, self.goal_reward, reward)
        reward = torch.where(collided[:, None], self.collision_reward, reward)
        terminated = at_target | collided[:, None]
        truncated = (self._steps >= self.max_steps)[:, None] & ~terminated
        if moved is not None:
            truncated = truncated & moved[:, None]
        obs.update(
            {
                "reward": reward,
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            }
        )
        return obs
