"""The ``navigate`` stage: its config holds the paper's numbers, and it runs end to end."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir

from navhrl.cli import CONFIG_DIR
from navhrl.config import AgentConfig, register_configs
from navhrl.nav_analysis import convergence_episode, table1_columns, table1_markdown, table2_row
from navhrl.pipeline import STAGES
from navhrl.stages.navigate import agent_config, agent_folder

register_configs()


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def test_agent_config_holds_the_paper_numbers() -> None:
    cfg = _compose("stage=navigate", "experiment=paper")
    agent = agent_config(cfg)
    assert isinstance(agent, AgentConfig) and agent.kind == "hrl" and "navigate" in STAGES
    assert agent.episodes == 44000 and agent.gamma == 0.99 and agent.option_steps == 100
    assert (agent.high.lr, agent.low.lr) == (5e-4, 1e-4)
    assert (agent.high.buffer_size, agent.low.buffer_size) == (3000, 8000)
    assert agent.high.batch_size == agent.low.batch_size == 32
    assert (agent.low.eps_init, agent.low.eps_end) == (1.0, 0.1)
    r = agent.rewards
    assert (r.node_change, r.subgoal, r.collision, r.step) == (-0.05, 0.2, -1.0, -0.01)
    assert cfg.env.goal_reward == 2.0 and cfg.env.collision_reward == -1.0
    assert cfg.env.max_steps == 1000 and cfg.map.nodes == 14
    flat = agent_config(_compose("agent=ddqn", "experiment=paper"))
    assert flat.kind == "ddqn" and flat.rewards.node_change == 0.0 and flat.low.lr == 1e-4
    assert flat.phase1_episodes == 0 and flat.episodes == 44000


def test_hrl_her_config_is_hrl_fast_with_the_diagnosis_settings() -> None:
    her = agent_config(_compose("experiment=paper", "agent=hrl_her"))
    fast = agent_config(_compose("experiment=paper", "agent=hrl_fast"))
    assert (her.hindsight, her.loss_function, her.max_grad_norm) == (1, "smooth_l1", 10.0)
    assert her.low.updates_per_transition * her.low.batch_size == 32  # samples per env step
    assert her.low.target_update == 1000 and her.target_subgoal and her.target_entry
    assert her.action_repeat == 8 and fast.action_repeat == 1  # only the recipe repeats moves
    assert (her.envs, her.high, her.episodes) == (fast.envs, fast.high, fast.episodes)


def test_hrl_units_preset_is_hrl_her_with_the_session_8_overrides() -> None:
    """``agent=hrl_units`` is ``agent=hrl_her`` with its five overrides: the same agent config and
    so the same agent folder (a run started with the overrides resumes under the preset)."""
    preset = _compose("experiment=paper", "agent=hrl_units")
    overrides = ["neighbour_subgoals=true", "no_return=true", "discount_unit=decision",
                 "option_unit=decision", "node_change_per=option"]  # fmt: skip
    spelled = _compose("experiment=paper", "agent=hrl_her", *[f"agent.{o}" for o in overrides])
    assert agent_config(preset) == agent_config(spelled)
    assert agent_folder(preset) == agent_folder(spelled)
    her = agent_config(_compose("experiment=paper", "agent=hrl_her"))
    assert (her.discount_unit, her.option_unit, her.node_change_per) == ("step",) * 3
    assert agent_folder(preset) != agent_folder(_compose("experiment=paper", "agent=hrl_her"))


def test_hrl_units_fast_preset_is_hrl_units_with_a_quarter_of_the_updates() -> None:
    """``agent=hrl_units_fast``: a quarter of ``hrl_units``' L_DQN updates (8 samples per stored
    transition instead of 32), target copies after as many transitions, nothing else changed
    (the same agent folder as the spelled-out overrides)."""
    fast = _compose("experiment=paper", "agent=hrl_units_fast")
    units = _compose("experiment=paper", "agent=hrl_units")
    spelled = _compose(
        "experiment=paper",
        "agent=hrl_units",
        "agent.low.updates_per_transition=0.03125",
        "agent.low.target_update=250",
    )
    assert agent_config(fast) == agent_config(spelled)
    assert agent_folder(fast) == agent_folder(spelled) != agent_folder(units)
    a, b = agent_config(fast), agent_config(units)
    assert a.low.batch_size * a.low.updates_per_transition == 8
    # stored transitions between target copies: 250 / (1/32) = 1000 / (1/8) = 8000
    assert a.low.target_update / a.low.updates_per_transition == (
        b.low.target_update / b.low.updates_per_transition
    )
    a.low.updates_per_transition, a.low.target_update = (
        b.low.updates_per_transition,
        b.low.target_update,
    )
    assert a == b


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
    for name in ("figure9.png", "figure10.png"):
        assert (run / name).stat().st_size > 10_000
    rows = list(csv.DictReader((run / "learning_curve.csv").open()))
    assert rows[0]["episode"] == "0" and int(rows[-1]["episode"]) >= 12
    assert "PC-GWR node" in (run / "table1.md").read_text()
    assert "Convergence Episodes" in (run / "table2.md").read_text()
    assert (run / "checkpoints" / "latest.json").is_file()
    assert summary["throughput"]["env_steps_per_s"] > 0
    _run([*base, f"hydra.run.dir={run}"], env)  # again: resumes from the last checkpoint
    again = json.loads((run / "summary.json").read_text())
    assert again["resumed_from"] is not None
    assert again["throughput"]["new_episodes"] == 0
    assert again["table2"] == summary["table2"]
    flat = tmp_path / "ddqn"
    _run([*base, "agent=ddqn", f"hydra.run.dir={flat}"], env)
    summary = json.loads((flat / "summary.json").read_text())
    assert summary["agent"] == "ddqn" and summary["table2"]["subgoals"] == 0
