"""TorchRL transforms that run navhrl's modules on an environment's observations.

``RatLabEnv -> EncoderTransform(place-cell network, "pixels" -> "place_cells")
-> EncoderTransform(HD-cell network, "pixels" -> "hd_cells")`` gives an env whose observations
carry the cell activities (Section 4.1); a map transform adds ``pc_node`` (Section 4.2).

:class:`PoseCacheTransform` is the drop-in for the place-cell ``EncoderTransform`` that training
uses: the same network's cells, precomputed on a pose grid (:class:`PoseCodeCache`) and looked
up at the env's ``pose`` instead of rendered and encoded, on an env built with
``pixels=False``. Both chains are ``TransformedEnv(NavigationEnv, Compose(cells, MapTransform))``;
with ``agent.place_filter`` a :class:`PlaceFilterTransform` goes between the two.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs.transforms import Transform

from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.modules.place_filter import PlaceFilter

__all__ = ["EncoderTransform", "MapTransform", "PlaceFilterTransform", "PoseCacheTransform"]


class EncoderTransform(Transform):
    """Apply a trained module to one observation key and write its output under another.

    Args:
        module: maps ``[..., *in_shape] -> [..., out_dim]`` (e.g. :class:`HierarchicalSFA`); it
            must be trained (``module.is_trained``) before the env is stepped.
        in_key: the observation it reads (``"pixels"``).
        out_key: the observation it adds (``"place_cells"``, ``"hd_cells"``).
        out_dim: output size; defaults to ``module.output_dim``.
        batch_size: frames per forward call, bounding memory for large env batches.
        input_dims: trailing dimensions of one input (3 for images ``[H, W, C]``; 1 for poses,
            which the ideal place cells read).
    """

    def __init__(
        self,
        module: nn.Module,
        in_key: str = "pixels",
        out_key: str = "place_cells",
        out_dim: int | None = None,
        batch_size: int = 1024,
        input_dims: int = 3,
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.module = module
        self.out_dim = int(out_dim if out_dim is not None else module.output_dim)
        self.batch_size = int(batch_size)
        self.input_dims = int(input_dims)

    def _check_trained(self) -> None:
        if not getattr(self.module, "is_trained", True):
            raise RuntimeError(
                f"{type(self.module).__name__} for {self.out_keys[0]!r} is not trained: fit it "
                "(or load a checkpoint) before using it in an env"
            )

    @torch.no_grad()
    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        self._check_trained()
        k = self.input_dims
        lead = obs.shape[:-k]
        flat = obs.reshape(-1, *obs.shape[-k:])
        parts = [
            self.module(flat[i : i + self.batch_size]) for i in range(0, len(flat), self.batch_size)
        ]
        out = torch.cat(parts) if parts else flat.new_zeros(0, self.out_dim, dtype=torch.float32)
        return out.to(torch.float32).reshape(*lead, self.out_dim)

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def _step(self, tensordict, next_tensordict):
        """A partial step (TorchRL's ``"_step"`` mask) encodes only the robots that moved; the
        others get zeros (nobody reads them)."""
        moved = tensordict.get("_step", None)
        if moved is None or bool(moved.all()):
            return self._call(next_tensordict)
        moved = moved.reshape(next_tensordict.batch_size)
        obs = next_tensordict.get(self.in_keys[0])
        out = torch.zeros(*moved.shape, self.out_dim, dtype=torch.float32, device=obs.device)
        if bool(moved.any()):
            out[moved] = self._apply_transform(obs[moved])
        next_tensordict.set(self.out_keys[0], out)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        in_spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*observation_spec.shape, self.out_dim),
            dtype=torch.float32,
            device=in_spec.device,
        )
        return observation_spec


class MapTransform(Transform):
    """Add the best-matching node of a topological map (a fitted :class:`GWR`) to observations.

    ``place_cells -> pc_node`` is self-localization, ``hd_cells -> hd_node`` orientation
    detection (Section 4.2). The node is an int64 index in ``[0, gwr.n_nodes)``.
    """

    def __init__(
        self, gwr: nn.Module, in_key: str = "place_cells", out_key: str = "pc_node"
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.gwr = gwr

    @torch.no_grad()
    def _apply_transform(self, cells: torch.Tensor) -> torch.Tensor:
        if not getattr(self.gwr, "is_fitted", True):
            raise RuntimeError(f"the map for {self.out_keys[0]!r} is not fitted")
        return self.gwr(cells)

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        device = observation_spec[self.in_keys[0]].device
        observation_spec[self.out_keys[0]] = Categorical(
            n=int(self.gwr.n_nodes), shape=observation_spec.shape, dtype=torch.int64, device=device
        )
        return observation_spec


class PoseCacheTransform(Transform):
    """Add the place cells of a :class:`PoseCodeCache` at each robot's ``pose`` (``[..., 3]``:
    x, y, heading): the trained network's cells, interpolated between grid poses
    (:meth:`PoseCodeCache.lookup`). The cells stand in for rendering and encoding; the pose
    itself never reaches the agent (it reads ``place_cells`` and the map's node).

    Args:
        cache: the pose-grid cache of the trained place-cell network.
        in_key: the pose observation it reads.
        out_key: the observation it adds.
    """

    def __init__(
        self, cache: PoseCodeCache, in_key: str = "pose", out_key: str = "place_cells"
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.cache = cache

    def _apply_transform(self, pose: torch.Tensor) -> torch.Tensor:
        if self.cache.cells.device != pose.device:
            self.cache = self.cache.to(pose.device)
        return self.cache.lookup(pose[..., :2], pose[..., 2])

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        device = observation_spec[self.in_keys[0]].device
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*observation_spec.shape, self.cache.n_cells), dtype=torch.float32, device=device
        )
        return observation_spec


class PlaceFilterTransform(Transform):
    """Replace each step's ``place_cells`` by a :class:`PlaceFilter`'s output, the belief over
    its prototypes riding along in the observation (``place_belief``): an episode's first frame
    starts it, every step updates it from the previous observation's. Since the belief is part of
    the observation, partial resets, evaluations that assemble their robots' observations and
    checkpoints carry it as they carry the cells. Goes between the cells' transform and the
    :class:`MapTransform`, which then reads the filtered cells.

    Args:
        place_filter: the fitted filter.
        cells_key: the observation it reads and overwrites.
        belief_key: the belief it adds.
    """

    def __init__(
        self,
        place_filter: PlaceFilter,
        cells_key: str = "place_cells",
        belief_key: str = "place_belief",
    ) -> None:
        super().__init__(in_keys=[cells_key], out_keys=[cells_key, belief_key])
        self.place_filter = place_filter
        self.cells_key, self.belief_key = cells_key, belief_key

    def _write(self, out: TensorDictBase, belief: torch.Tensor) -> TensorDictBase:
        out.set(self.belief_key, belief)
        out.set(self.cells_key, self.place_filter.decode(belief))
        return out

    @torch.no_grad()
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._write(
            tensordict_reset, self.place_filter.start(tensordict_reset[self.cells_key])
        )

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        if self.belief_key not in tensordict:
            raise KeyError(
                f"PlaceFilterTransform needs the previous observation's {self.belief_key!r} in "
                "the step's input (reset the env first, and keep the key in the observations)"
            )
        belief = self.place_filter.update(
            tensordict[self.belief_key], next_tensordict[self.cells_key]
        )
        return self._write(next_tensordict, belief)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        cells = observation_spec[self.cells_key]
        observation_spec[self.belief_key] = Unbounded(
            shape=(*observation_spec.shape, self.place_filter.n_prototypes),
            dtype=torch.float32,
            device=cells.device,
        )
        return observation_spec
