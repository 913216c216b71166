"""Small navigation worlds for the agent tests.

``coordinate_cache`` is a pose-grid cache whose "place cells" are known functions of the pose
(normalised x and y) and :class:`BandMap` a map whose nodes are vertical bands of the arena: they
make the reward and checkpoint tests independent of SFA training. The learning test uses real
encoders instead.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn
from torchrl.envs import Compose, TransformedEnv

from navhrl.config import AgentConfig, LevelConfig
from navhrl.envs import Layout, PanoramaRenderer, World
from navhrl.envs.navigation_env import NavigationEnv
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.trainers.navigation import NavigationTrainer
from navhrl.transforms import MapTransform, PoseCacheTransform

CORRIDOR = Layout(
    name="corridor",
    boundary=((0, 0), (10, 0), (10, 4), (0, 4)),
    start=(2.0, 2.0),
    target=(8.0, 2.0),
)


def coordinate_cache(world: World, spacing: float, bands: int, n_cells: int = 4) -> PoseCodeCache:
    """Cells ``[x / X, y / Y, 0, ...]`` at every grid pose (``bands`` is :class:`BandMap`'s;
    interpolation keeps the cells linear in the pose)."""
    grid, (nx, ny) = PoseCodeCache.grid_positions(world, spacing)
    x0, y0, x1, y1 = world.bounds
    feat = torch.zeros(nx, ny, n_cells)
    feat[..., 0] = (grid[..., 0] - x0) / (x1 - x0)
    feat[..., 1] = (grid[..., 1] - y0) / (y1 - y0)
    cells = feat[:, :, None, :].expand(nx, ny, 8, n_cells).contiguous()
    return PoseCodeCache((x0, y0), spacing, cells, torch.ones(nx, ny, dtype=torch.bool))


class BandMap(nn.Module):
    """A map of ``n_nodes`` vertical bands: node ``floor(n_nodes * cells[..., 0])`` (the
    normalised x of :func:`coordinate_cache`), with ``n_nodes`` as a fitted GWR has it."""

    def __init__(self, n_nodes: int) -> None:
        super().__init__()
        self.n_nodes = int(n_nodes)

    def forward(self, cells: torch.Tensor) -> torch.Tensor:
        # a hair below the border: x = 5 of 10 in 2 bands is band 1, as float rounding allows
        band = torch.floor(cells[..., 0] * self.n_nodes + 1e-6).long()
        return band.clamp(0, self.n_nodes - 1)


def env_factory(cache: PoseCodeCache, node_map: int | nn.Module, world: World, **env_kw):
    """``make_env(batch, start_mode, seed)``: ``NavigationEnv(pixels=False)`` ->
    ``PoseCacheTransform(cache)`` -> ``MapTransform(node_map)`` (an int: a :class:`BandMap` of
    that many nodes)."""
    renderer = PanoramaRenderer(world)
    if isinstance(node_map, int):
        node_map = BandMap(node_map)

    def make_env(batch: int, start_mode: str, seed: int) -> TransformedEnv:
        env = NavigationEnv(
            world,
            batch_size=batch,
            seed=seed,
            start_mode=start_mode,
            renderer=renderer,
            pixels=False,
            **env_kw,
        )
        cells = PoseCacheTransform(cache, "pose", "place_cells")
        return TransformedEnv(env, Compose(cells, MapTransform(node_map, "place_cells", "pc_node")))

    return make_env


#: the paper's rules (``agent=paper``'s), on which the unit tests switch one rule at a time
PAPER_RULES = {
    "hindsight": 0,
    "action_repeat": 1,
    "discount_unit": "step",
    "option_unit": "step",
    "node_change_per": "step",
    "target_subgoal": False,
    "target_entry": False,
    "neighbour_subgoals": False,
    "no_return": False,
    "no_reverse": False,
}

#: the same rules as the default recipe (``agent=hrl``, the schema's defaults) has them
RECIPE_RULES = {key: getattr(AgentConfig(), key) for key in PAPER_RULES}


def build_trainer(
    cfg: AgentConfig,
    make_env,
    n_cells: int,
    n_nodes: int,
    node_cells: torch.Tensor | None = None,
    cell_stats=None,
    subgoal_edges: torch.Tensor | None = None,
    local_code=None,
    **rules,
) -> NavigationTrainer:
    """A :class:`NavigationTrainer` on ``cfg`` with the given ``rules`` (agent config fields)
    changed; ``subgoal_edges`` switch ``neighbour_subgoals`` on."""
    rules.setdefault("neighbour_subgoals", subgoal_edges is not None or cfg.neighbour_subgoals)
    cfg = dataclasses.replace(cfg, **rules)
    return NavigationTrainer(
        cfg,
        make_env,
        n_cells,
        n_nodes,
        node_cells,
        cell_stats,
        subgoal_edges=subgoal_edges,
        local_code=local_code,
    )


def small_agent(kind: str = "hrl", **overrides) -> AgentConfig:
    """A tiny, fast agent config (the paper's learning rates, discount and rules)."""
    level = {"batch_size": 32, "updates_per_transition": 0.25, "warmup": 64}
    cfg = AgentConfig(
        kind=kind,
        episodes=40,
        envs=4,
        phase1_episodes=8 if kind == "hrl" else 0,
        phase1_option_steps=10,
        option_steps=30,
        high=LevelConfig(
            hidden=[16, 16],
            lr=5e-4,
            buffer_size=500,
            target_update=20,
            eps_anneal_episodes=20,
            **level,
        ),
        low=LevelConfig(
            hidden=[32, 32],
            lr=1e-4,
            buffer_size=1000,
            target_update=20,
            eps_anneal_episodes=30,
            **level,
        ),
        eval_every=10,
        eval_episodes=2,
        checkpoint_every=20,
        **PAPER_RULES,
    )
    for key, value in overrides.items():
        setattr(cfg, key, value)
    return cfg


def same(a, b) -> bool:
    """Equal trees of dicts, lists, tensors and numbers (NaNs equal: compared by ``repr``)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return repr(a) == repr(b)


def checkpoints_in_order(folder) -> list:
    """The checkpoint folders ``ep-<episodes>`` under ``folder``, oldest first."""
    return sorted(folder.glob("ep-*"), key=lambda p: int(p.name.split("-")[1]))


def corridor_recipe_trainer(kind: str, cfg: AgentConfig | None = None, local_code=None, **settings):
    """A trainer of the default recipe's rules (HRL: the learned target node, hindsight, action
    repeat, neighbour subgoals on a chain of 4 nodes) on the corridor, 30 episodes, validated,
    evaluated and checkpointed every 5 episodes; ``settings``: further agent settings;
    ``local_code``: the networks' input layer with ``input_code="local"``."""
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    base = cfg or small_agent(
        kind, envs=4, eval_episodes=2, episodes=30, eval_every=5, checkpoint_every=5
    )
    cfg = dataclasses.replace(
        base, validation_episodes=6, **(RECIPE_RULES if kind == "hrl" else {}), **settings
    )
    make_env = env_factory(cache, 4, world, step_size=0.5, target_radius=0.6, max_steps=80)
    edges = torch.tensor([[0, 1], [1, 2], [2, 3]]) if kind == "hrl" else None
    return build_trainer(
        cfg,
        make_env,
        cache.n_cells,
        4,
        cache.cells[::6, 4, 0],
        subgoal_edges=edges,
        local_code=local_code,
    )
