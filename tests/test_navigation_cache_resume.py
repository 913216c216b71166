"""The pose-grid cache agrees with the live encoder path (exactly at grid poses, closely between
them); training checkpoints resume exactly."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from navhrl.envs import PanoramaRenderer, RatLabEnv, World
from navhrl.envs.navigation_env import NavigationEnv, compass_index
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.io import DamagedFileError, save_tensors
from navhrl.modules import GWR, HierarchicalSFA, PlaceFilter
from navhrl.state_io import load_tree, save_tree
from navhrl.trainers.navigation import NavigationTrainer, latest_checkpoint
from navhrl.transforms import (
    EncoderTransform,
    MapTransform,
    PlaceFilterTransform,
    PoseCacheTransform,
)
from tests.nav_worlds import CORRIDOR, build_trainer, coordinate_cache, env_factory, small_agent

SMALL = [
    {"grid": (63, 9), "field": (10, 8), "stride": (5, 4), "sfa_dim": 6, "output_dim": 6},
    {"grid": (8, 2), "field": (14, 6), "stride": (7, 3), "sfa_dim": 6, "output_dim": 6},
    {"grid": (1, 1), "field": (8, 2), "sfa_dim": 6},
]


@pytest.fixture(scope="module")
def encoded_corridor():
    """A small place-cell network and a 3-node map trained on frames of the corridor."""
    world = World(CORRIDOR)
    renderer = PanoramaRenderer(world)
    env = RatLabEnv(world, batch_size=4, seed=0, renderer=renderer, step_size=0.5)
    frames = env.rollout(30, break_when_any_done=False)["next", "pixels"]
    net = HierarchicalSFA(5, layers=SMALL).fit(list(frames))
    cells = net(frames.reshape(-1, *frames.shape[2:]))
    gwr = GWR.fit_to_size(cells, 3, max_epochs=3)
    cache = PoseCodeCache.build(renderer, net, spacing=0.5)
    return world, renderer, net, gwr, cache


def _live_and_cached(world, renderer, net, gwr, cache, **kw):
    live = TransformedEnv(
        NavigationEnv(world, renderer=renderer, **kw),
        Compose(
            EncoderTransform(net, "pixels", "place_cells"),
            MapTransform(gwr, "place_cells", "pc_node"),
        ),
    )
    cached = TransformedEnv(
        NavigationEnv(world, renderer=renderer, pixels=False, **kw),
        Compose(PoseCacheTransform(cache), MapTransform(gwr, "place_cells", "pc_node")),
    )
    return live, cached


def test_cache_equals_live_transforms_at_grid_poses(encoded_corridor) -> None:
    world, renderer, net, gwr, cache = encoded_corridor
    kw = {"batch_size": 2, "seed": 3, "step_size": 0.5, "start_mode": "fixed"}
    check_env_specs(_live_and_cached(world, renderer, net, gwr, cache, **kw)[1])
    live, cached = _live_and_cached(world, renderer, net, gwr, cache, **kw)
    a, b = live.reset(), cached.reset()
    assert a.get("pixels", None) is not None and b.get("pixels", None) is None  # no rendering
    # E, N, W, S moves of one grid step keep both robots on grid poses (start (2, 2))
    moves = torch.tensor([[0, 2], [0, 0], [2, 0], [4, 6], [6, 4], [0, 2], [0, 2], [2, 6]])
    checked = 0
    for step in range(len(moves) + 1):
        assert torch.equal(a["pose"], b["pose"])
        assert torch.allclose(a["place_cells"], b["place_cells"], atol=1e-5), step
        assert torch.equal(a["pc_node"], b["pc_node"]), step
        checked += 1
        if step == len(moves):
            break
        a = live.step(a.set("action", moves[step]))["next"]
        b = cached.step(b.set("action", moves[step]))["next"]
    assert checked == len(moves) + 1
    # and the cache holds exactly the network's output at its grid poses
    pos = torch.tensor([[2.0, 2.0], [7.5, 3.0], [0.5, 1.0]])
    heading = torch.tensor([0.0, 3 * math.pi / 4, 3 * math.pi / 2])
    cells = cache.lookup(pos, heading)
    direct = net(renderer.render(pos, heading))
    assert torch.allclose(cells, direct, atol=1e-5)


def test_trainer_runs_on_the_live_encoder_path(encoded_corridor) -> None:
    world, renderer, net, gwr, _ = encoded_corridor

    def make_env(batch, start_mode, seed):
        env = NavigationEnv(
            world,
            batch_size=batch,
            seed=seed,
            start_mode=start_mode,
            renderer=renderer,
            step_size=0.5,
            max_steps=20,
        )
        return TransformedEnv(env, Compose(EncoderTransform(net), MapTransform(gwr)))

    cfg = small_agent("hrl", envs=2, eval_episodes=1, phase1_episodes=0)
    trainer = build_trainer(cfg, make_env, net.output_dim, gwr.n_nodes, gwr.weights)
    history = trainer.train(3)
    assert trainer.episodes >= 3 and len(history) == 2 and trainer.env_steps > 0
    assert len(trainer.low.buffer) == trainer.env_steps and len(trainer.high.buffer) >= 3
    assert 1 <= history[-1]["length"] <= 20


def test_cache_lookup_interpolates_bilinearly_and_roundtrips(encoded_corridor, tmp_path) -> None:
    """Known answers: cells ``x``, ``y`` and ``x * y`` are bilinear, so the lookup reproduces
    them anywhere inside the raster; ``x^2`` is off by ``(x - x0)(x0 + h - x)`` between grid
    points ``x0`` and ``x0 + h``; outside the raster the border values hold; each heading reads
    its own slice."""
    world, _, _, _, cache = encoded_corridor
    grid, (nx, ny) = PoseCodeCache.grid_positions(world, 0.5)
    x, y = grid[..., 0].double(), grid[..., 1].double()
    feat = torch.stack([x, y, x * y, x * x], -1)
    cells = feat[:, :, None].expand(nx, ny, 8, 4).clone()
    cells[:, :, 3] += 100.0  # heading 3 (135 deg) differs
    toy = PoseCodeCache((0.0, 0.0), 0.5, cells.float(), torch.ones(nx, ny, dtype=torch.bool))
    pos = torch.tensor([[2.2, 1.76], [7.33, 0.1], [0.05, 3.9]])
    got = toy.lookup(pos, torch.zeros(3)).double()
    px, py = pos[:, 0].double(), pos[:, 1].double()
    torch.testing.assert_close(got[:, :3], torch.stack([px, py, px * py], -1), atol=1e-4, rtol=0)
    x0 = torch.floor(px / 0.5) * 0.5
    torch.testing.assert_close(got[:, 3], px * px + (px - x0) * (x0 + 0.5 - px), atol=1e-4, rtol=0)
    outside = toy.lookup(torch.tensor([[100.0, -5.0]]), torch.tensor([0.3]))
    torch.testing.assert_close(outside[0, :2], torch.tensor([10.0, 0.0]))
    turned = toy.lookup(pos, torch.full((3,), 3 * math.pi / 4)) - toy.lookup(pos, torch.zeros(3))
    torch.testing.assert_close(turned, torch.full((3, 4), 100.0))
    assert compass_index(torch.tensor([2 * math.pi - 0.1, math.pi / 4 + 0.2])).tolist() == [0, 1]
    path = cache.save(tmp_path / "cache.safetensors")
    loaded = PoseCodeCache.load(path)
    assert loaded.origin == cache.origin and loaded.spacing == cache.spacing
    assert torch.equal(loaded.cells, cache.cells) and torch.equal(loaded.free, cache.free)
    data = bytearray(path.read_bytes())
    data[-5] ^= 0xFF  # one flipped byte in the cells
    path.write_bytes(bytes(data))
    with pytest.raises(DamagedFileError, match=r"cache\.safetensors"):
        PoseCodeCache.load(path)
    path.write_bytes(b"garbage")
    with pytest.raises(DamagedFileError, match=r"cache\.safetensors"):
        PoseCodeCache.load(path)
    save_tensors(path, {"cells": cache.cells, "free": cache.free}, {"spacing": "0.5"})
    with pytest.raises(DamagedFileError, match=r"is not a pose-grid cache \(KeyError\('origin'\)"):
        PoseCodeCache.load(path)
    nan_cells = cache.cells.clone()
    nan_cells.view(-1)[7] = float("nan")
    PoseCodeCache(cache.origin, cache.spacing, nan_cells, cache.free).save(path)
    with pytest.raises(DamagedFileError, match=r"NaN or infinite place cells"):
        PoseCodeCache.load(path)


def test_training_state_tree_roundtrip(tmp_path) -> None:
    opt = torch.optim.Adam([torch.nn.Parameter(torch.randn(3))], lr=1e-3)
    opt.param_groups[0]["params"][0].grad = torch.ones(3)
    opt.step()
    tree = {
        "optim": opt.state_dict(),
        "rng": torch.get_rng_state(),
        "n": 3,
        "x": float("nan"),
        "rows": [{"a": 1.5}],
        "size": torch.Size([2, 3]),
        "none": None,
    }
    back = load_tree(save_tree(tmp_path / "s.safetensors", tree))
    assert back["optim"]["param_groups"][0]["betas"] == (0.9, 0.999)
    assert torch.equal(
        back["optim"]["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"]
    )
    assert torch.equal(back["rng"], tree["rng"]) and back["n"] == 3 and math.isnan(back["x"])
    assert (
        back["size"] == torch.Size([2, 3]) and back["rows"] == [{"a": 1.5}] and back["none"] is None
    )
    fresh = torch.optim.Adam([torch.nn.Parameter(torch.randn(3))], lr=1e-3)
    fresh.load_state_dict(back["optim"])


def _trainer(kind: str, repeat: int = 1, filtered: bool = False) -> NavigationTrainer:
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=60)
    if filtered:  # the place filter's belief in flight across the checkpoint
        cells = cache.cells[cache.free].reshape(-1, cache.n_cells)
        place_filter = PlaceFilter.fit(cells, torch.arange(len(cells)) // 8, 8)
        plain = make_env

        def make_env(batch, start_mode, seed):
            env = plain(batch, start_mode, seed)
            env.transform.insert(1, PlaceFilterTransform(place_filter))
            return env

    extra = {"action_repeat": repeat, "hindsight": 1 if kind == "hrl" else 0} if repeat > 1 else {}
    return build_trainer(
        small_agent(kind), make_env, cache.n_cells, 4, cache.cells[::6, 4, 0], **extra
    )


def _snapshot(trainer: NavigationTrainer) -> dict:
    state = trainer.state_dict()
    state.pop("timings")
    for learner in (trainer.low, trainer.high):
        if learner is not None:
            state[f"buffer_{id(learner)}"] = learner.buffer[: len(learner.buffer)]
    return state


def _assert_same(a, b, path="") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    elif hasattr(a, "keys"):  # TensorDict
        assert (a == b).all(), path
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    else:
        assert a == b, path


@pytest.mark.parametrize(
    ("kind", "repeat", "filtered"),
    [("hrl", 1, False), ("ddqn", 1, False), ("hrl", 3, False), ("hrl", 1, True)],
)
def test_resume_continues_the_same_run(tmp_path, kind, repeat, filtered) -> None:
    """40 episodes in one go == 20 episodes, a fresh process-like restart from the checkpoint,
    then 20 more: the same learning curve, networks, optimisers, memories and counters (also
    with repeated actions in flight and hindsight, and with the place filter's beliefs)."""
    full = _trainer(kind, repeat, filtered)
    full.train(40, tmp_path / "full")
    part = _trainer(kind, repeat, filtered)
    part.train(20, tmp_path / "part")  # the "killed" run's last checkpoint is at episode >= 20
    assert part.history[-1]["episode"] >= 20 and part.episodes < 40
    assert ("place_belief" in part._obs) == filtered
    resumed = _trainer(kind, repeat, filtered)
    ckpt = latest_checkpoint(tmp_path / "part")
    assert ckpt is not None and ckpt.name == f"ep-{part.episodes:07d}"
    resumed.load(ckpt)
    resumed.train(40, tmp_path / "part")
    assert [r["episode"] for r in resumed.history] == [r["episode"] for r in full.history]
    names = [r["episode"] for r in full.history]
    assert names[0] == 0 and len(names) >= 4
    sa, sb = _snapshot(full), _snapshot(resumed)
    bufs_a = {k: v for k, v in sa.items() if k.startswith("buffer_")}
    bufs_b = {k: v for k, v in sb.items() if k.startswith("buffer_")}
    for x, y in zip(bufs_a.values(), bufs_b.values(), strict=True):
        assert (x == y).all()
    _assert_same(
        {k: v for k, v in sa.items() if not k.startswith("buffer_")},
        {k: v for k, v in sb.items() if not k.startswith("buffer_")},
    )
    assert full.low.updates > 0
    other = "ddqn" if kind == "hrl" else "hrl"
    with pytest.raises(ValueError, match="another agent"):
        _trainer(other).load(ckpt)


def test_a_partial_step_moves_renders_and_encodes_only_the_active_robots(encoded_corridor) -> None:
    """TorchRL's ``"_step"`` mask: the masked-out robot keeps its pose and step count, is
    neither rendered nor encoded (zeros), reports no reward or done; the others get the full
    step's observation (exactly, the place cells up to float rounding)."""
    world, renderer, net, gwr, cache = encoded_corridor
    kw = {"batch_size": 3, "seed": 1, "step_size": 0.5, "start_mode": "random"}
    full, part = (_live_and_cached(world, renderer, net, gwr, cache, **kw)[0] for _ in range(2))
    a, b = full.reset(), part.reset()
    before = part.base_env.get_state()
    action = torch.tensor([0, 2, 4])
    a = full.step(a.set("action", action))["next"]
    b = part.step(b.set("action", action).set("_step", torch.tensor([True, False, True])))["next"]
    after = part.base_env.get_state()
    assert torch.equal(after["pos"][1], before["pos"][1]) and int(after["steps"][1]) == 0
    assert int(after["steps"][0]) == int(after["steps"][2]) == 1
    assert not bool(b["done"][1]) and float(b["reward"][1]) == 0.0
    assert bool((b["pixels"][1] == 0).all()) and bool((b["place_cells"][1] == 0).all())
    for key in ("pose", "pixels", "pc_node", "reward", "done"):
        assert torch.equal(a[key][[0, 2]], b[key][[0, 2]]), key
    # the network encodes 2 frames here and 3 there: on some CPUs the BLAS rounds differently
    # for other batch sizes (float32 rounding, not a different result)
    torch.testing.assert_close(a["place_cells"][[0, 2]], b["place_cells"][[0, 2]])
