"""The ``navigate`` stage: its config holds the paper's numbers, and it runs end to end."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from navhrl.cli import CONFIG_DIR
from navhrl.config import AgentConfig, register_configs
from navhrl.pipeline import STAGES
from navhrl.stages.navigate import agent_config
from navhrl.stages.navigate_analysis import (
    convergence_episode,
    failure_anatomy,
    loop_period,
    node_mean_cells,
    table1_columns,
    table1_markdown,
    table2_row,
)

register_configs()


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def test_agent_config_holds_the_paper_numbers() -> None:
    """``agent=paper`` is the paper's recipe as printed; the default ``agent=hrl`` keeps its
    numbers (learning rates, buffers, discount, rewards, option limit) and batches them."""
    cfg = _compose("stage=navigate", "experiment=paper", "agent=paper")
    agent = agent_config(cfg)
    assert isinstance(agent, AgentConfig) and agent.kind == "hrl" and "navigate" in STAGES
    assert agent.episodes == 44000 and agent.gamma == 0.99 and agent.option_steps == 100
    assert (agent.high.lr, agent.low.lr) == (5e-4, 1e-4)
    assert (agent.high.buffer_size, agent.low.buffer_size) == (3000, 8000)
    assert agent.high.batch_size == agent.low.batch_size == 32
    assert agent.low.updates_per_transition == agent.high.updates_per_transition == 1.0
    assert (agent.low.eps_init, agent.low.eps_end) == (1.0, 0.1)
    assert (agent.envs, agent.action_repeat, agent.hindsight, agent.loss_function) == (
        1, 1, 0, "l2"
    )  # fmt: skip
    assert not (agent.neighbour_subgoals or agent.no_return or agent.target_subgoal)
    r = agent.rewards
    assert (r.node_change, r.subgoal, r.collision, r.step) == (-0.05, 0.2, -1.0, -0.01)
    assert cfg.env.goal_reward == 2.0 and cfg.env.collision_reward == -1.0
    assert cfg.env.max_steps == 1000 and cfg.map.nodes == 14
    recipe = agent_config(_compose("experiment=paper"))
    for key in ("gamma", "option_steps", "episodes", "rewards"):
        assert getattr(recipe, key) == getattr(agent, key), key
    for level in ("high", "low"):
        a, b = getattr(recipe, level), getattr(agent, level)
        assert (a.lr, a.buffer_size, a.hidden) == (b.lr, b.buffer_size, b.hidden)
        # the same samples per transition: 32 (H: 128 every 4th; L: 256 every 8th decision)
        assert a.batch_size * a.updates_per_transition == 32
    flat = agent_config(_compose("agent=ddqn", "experiment=paper"))
    assert flat.kind == "ddqn" and flat.rewards.node_change == 0.0 and flat.low.lr == 1e-4
    assert flat.phase1_episodes == 0 and flat.episodes == 44000 and flat.hindsight == 0
    # the flat baseline acts in the recipe's units: the same repeat and discount
    assert (flat.action_repeat, flat.discount_unit) == (recipe.action_repeat, recipe.discount_unit)
    assert flat.low == recipe.low and flat.envs == recipe.envs


def test_the_default_agent_is_the_schemas_recipe() -> None:
    """One source for the recipe's defaults: ``agent=hrl`` (the default) composes to the
    schema's own :class:`AgentConfig` (only the seed interpolation aside); the laptop experiment
    changes sizes and schedules only (episodes, updates), never a rule of the recipe."""
    recipe = agent_config(_compose("experiment=paper"))
    assert recipe == AgentConfig(seed=recipe.seed)
    laptop = agent_config(_compose())
    rules = ("kind", "gamma", "hindsight", "action_repeat", "discount_unit", "option_unit",
             "node_change_per", "target_subgoal", "target_entry", "neighbour_subgoals",
             "no_return", "loss_function", "max_grad_norm", "rewards", "smdp")  # fmt: skip
    for key in rules:
        assert getattr(laptop, key) == getattr(recipe, key), key
    assert laptop.episodes < recipe.episodes and laptop.envs == recipe.envs
    assert laptop.low.updates_per_transition == recipe.low.updates_per_transition
    assert laptop.low.update_scale < recipe.low.update_scale == 1.0


def test_agent_config_typo_is_an_error() -> None:
    with pytest.raises(Exception, match="lerning_rate"):
        _compose("agent.low.lerning_rate=1")


def test_convergence_episode_definition() -> None:
    episodes = [0, 100, 200, 300, 400, 500]
    rewards = [-1.0, 0.5, 1.8, 1.5, 1.75, 1.7]
    success = [0.0, 0.5, 1.0, 1.0, 1.0, 1.0]
    # plateau of the last 3 = 1.65, band 0.165: 1.5 is inside, 0.5 is not -> converged at 200
    assert convergence_episode(episodes, rewards, success, tol=0.1, window=3) == 200
    assert convergence_episode(episodes, rewards, success, tol=0.07, window=3) == 400
    low = [0.0, 0.0, 0.5, 0.5, 0.5, 0.5]
    assert convergence_episode(episodes, rewards, low, window=3) is None  # never reaches it
    assert convergence_episode([], [], []) is None
    history = [
        {"episode": e, "reward": r, "success": s, "length": 100.0 + e}
        for e, r, s in zip(episodes, rewards, success, strict=True)
    ]
    row = table2_row(history, 14, window=3)
    assert row["convergence_episode"] == 200 and row["subgoals"] == 14
    assert abs(row["final_reward"] - 1.65) < 1e-9 and row["avg_trajectory_length"] == 500.0
    assert (row["evaluations_after_convergence"], row["fallbacks_after_convergence"]) == (4, 0)
    history[3]["success"] = 0.75  # a converged run that falls back once (reward still in band)
    row = table2_row(history, 14, window=3)
    assert (row["evaluations_after_convergence"], row["fallbacks_after_convergence"]) == (4, 1)


def test_node_mean_cells_is_the_mean_of_the_frames_each_node_wins() -> None:
    cells = torch.tensor([[1.0, 0.0], [3.0, 2.0], [10.0, -4.0], [0.0, 0.0]])
    nodes = torch.tensor([0, 0, 2, 0])
    means = node_mean_cells(cells, nodes, 3)
    torch.testing.assert_close(means[0], torch.tensor([4 / 3, 2 / 3]))
    torch.testing.assert_close(means[2], torch.tensor([10.0, -4.0]))
    assert bool(means[1].isnan().all())  # wins no frame
    assert table1_markdown([{"episode": 5, "subgoals": [2, -1, 0]}]).splitlines()[3] == "| 2 | - |"
    with pytest.raises(ValueError, match=r"nodes must lie in \[0, 2\], got \[0, 3\]"):
        node_mean_cells(cells, torch.tensor([0, 3, 1, 1]), 3)


def _swing(period: int, steps: int, start: float = 0.0) -> torch.Tensor:
    """Positions that walk east by ``start`` steps, then cycle through ``period`` points."""
    ring = torch.tensor([[float(k), float(k % 2)] for k in range(period)])
    walk = torch.stack([torch.arange(start) * 0.2 - 10, torch.zeros(int(start))], -1)
    return torch.cat([walk, ring.repeat(steps // period + 1, 1)[:steps]])


def test_loop_period_finds_the_smallest_period_of_the_last_steps() -> None:
    assert loop_period(_swing(2, 300)) == 2
    assert loop_period(_swing(4, 300, start=50)) == 4
    assert loop_period(_swing(6, 250, start=600)) == 6  # the walk lies before the window
    line = torch.stack([torch.arange(300) * 0.2, torch.zeros(300)], -1)
    assert loop_period(line) is None
    assert loop_period(_swing(2, 100, start=250), window=200) is None  # the loop is too young
    with pytest.raises(ValueError, match=r"path must be \[T, 2\], got \(300,\)"):
        loop_period(torch.zeros(300))


def test_failure_anatomy_sorts_the_failed_episodes() -> None:
    n, steps = 5, 300
    paths = torch.zeros(n, steps + 1, 2)
    paths[1] = _swing(2, steps + 1)
    paths[2] = _swing(4, steps + 1)
    paths[3, :, 0] = torch.arange(steps + 1) * 0.2  # wanders off to the east
    success = torch.tensor([True, False, False, False, False])
    collided = torch.tensor([False, False, False, False, True])
    length = torch.tensor([120, steps, steps, steps, 3])
    out = failure_anatomy(paths, length, success, collided)
    assert out == {"collision": 1, "loop": 2, "no_loop": 1, "loop_periods": {"2": 1, "4": 1}}


def test_table1_columns_and_markdown() -> None:
    table = [{"episode": e, "subgoals": [e % 3, 1, 2]} for e in range(0, 1100, 100)]
    cols = table1_columns(table, 4)
    assert [c["episode"] for c in cols] == [100, 400, 700, 1000]
    text = table1_markdown(cols)
    assert text.splitlines()[0].startswith("| PC-GWR node | episode 100")
    assert text.splitlines()[2] == "| 1 | 2 | 2 | 2 | 2 |"  # 1-based nodes and subgoals


def _run(args: list[str], env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(args, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_navigate_stage_smoke_run_and_resume(tmp_path) -> None:
    """`navhrl stage=navigate debug=smoke` trains on the cached smoke maps and writes the curve,
    Tables 1-2, Figures 9-10 and checkpoints; rerun in the same folder, it resumes and stops."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    base = [
        sys.executable,
        "-m",
        "navhrl.cli",
        "stage=navigate",
        "debug=smoke",
        f"paths.cache_dir={tmp_path}/cache",
    ]
    run = tmp_path / "hrl"
    _run([*base, f"hydra.run.dir={run}"], env)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stage"] == "navigate" and summary["agent"] == "hrl"
    assert summary["resumed_from"] is None and summary["subgoals"] == 6
    assert summary["table2"]["episodes"] >= 12
    kept = summary["kept_policy"]  # the best validated policy: one of the evaluations
    rows = list(csv.DictReader((run / "learning_curve.csv").open()))
    best = max(rows, key=lambda r: (float(r["val_success"]), float(r["val_reward"])))
    assert (kept["success"], kept["reward"]) == (
        float(best["val_success"]),
        float(best["val_reward"]),
    )
    for name in ("figure9.png", "figure10.png"):
        assert (run / name).stat().st_size > 10_000
    rows = list(csv.DictReader((run / "learning_curve.csv").open()))
    assert rows[0]["episode"] == "0" and int(rows[-1]["episode"]) >= 12
    assert "PC-GWR node" in (run / "table1.md").read_text()
    assert "| Paradigm | Subgoals | Runs | Converged |" in (run / "table2.md").read_text()
    assert (run / "checkpoints" / "latest.json").is_file()
    assert summary["throughput"]["env_steps_per_s"] > 0
    final = summary["final_evaluation"]  # live chain and cache, fixed and random starts
    assert set(final["success"]) == {"live_fixed", "live_random", "cache_fixed", "cache_random"}
    assert summary["table2"]["success_rate"] == final["success"]["live_fixed"]
    assert set(final["cache_minus_live_points"]) == {"fixed", "random"}
    _run([*base, f"hydra.run.dir={run}"], env)  # again: resumes from the last checkpoint
    again = json.loads((run / "summary.json").read_text())
    assert again["resumed_from"] is not None
    assert again["throughput"]["new_episodes"] == 0
    assert again["table2"] == summary["table2"]
    flat = tmp_path / "ddqn"
    _run([*base, "agent=ddqn", f"hydra.run.dir={flat}"], env)
    summary = json.loads((flat / "summary.json").read_text())
    assert summary["agent"] == "ddqn" and summary["table2"]["subgoals"] == 0
    filtered = tmp_path / "filtered"  # the place filter between the cells and the map
    _run([*base, "agent.place_filter=16", f"hydra.run.dir={filtered}"], env)
    summary = json.loads((filtered / "summary.json").read_text())
    assert set(summary["final_evaluation"]["success"]) == set(final["success"])
    assert "PC-GWR node" in (filtered / "table1.md").read_text()
