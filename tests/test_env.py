"""The TorchRL environment and its Gymnasium view."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import navhrl  # noqa: F401  (registers navhrl/RatLab-v0)
from navhrl.envs import RatLabEnv


@pytest.mark.parametrize("batch", [1, 8])
def test_check_env_specs(batch: int) -> None:
    check_env_specs(RatLabEnv(batch_size=batch))


def test_rollout_shapes() -> None:
    env = RatLabEnv(batch_size=4)
    td = env.rollout(12, break_when_any_done=False)
    assert td.batch_size == (4, 12)
    assert td["next", "pixels"].shape == (4, 12, 40, 320, 3)
    assert td["next", "pixels"].dtype == torch.uint8
    assert td["next", "pose"].shape == (4, 12, 3)
    assert td["action"].shape == (4, 12)
    assert td["next", "reward"].shape == (4, 12, 1)


def test_same_seed_same_frames() -> None:
    def run(seed: int) -> TensorDict:
        env = RatLabEnv(batch_size=2, seed=seed)
        actions = torch.tensor([[0, 3], [2, 2], [5, 1]])
        td = env.reset()
        frames = [td["pixels"]]
        for a in actions:
            td = env.step(td.set("action", a))["next"]
            frames.append(td["pixels"])
        return torch.stack(frames)

    assert torch.equal(run(7), run(7))
    assert not torch.equal(run(7), run(8))


def _env_at(x: float, y: float, **kw) -> tuple[RatLabEnv, TensorDict]:
    env = RatLabEnv(batch_size=1, **kw)
    td = env.reset()
    env._pos[:] = torch.tensor([x, y])
    return env, td


def test_target_reward_and_termination() -> None:
    env, td = _env_at(54.0 - 2.1, 34.0)  # 2.1 west of the target (radius 2)
    out = env.step(td.set("action", torch.tensor([0])))["next"]  # east
    assert out["reward"].item() == 2.0 and out["terminated"].item() and out["at_target"].item()


def test_collision_reward_and_termination() -> None:
    env, td = _env_at(0.6, 20.0)
    out = env.step(td.set("action", torch.tensor([4])))["next"]  # west into the wall
    assert out["reward"].item() == -1.0 and out["terminated"].item() and out["collided"].item()


def test_truncation_after_max_steps() -> None:
    env, td = _env_at(30.0, 5.0, max_steps=3)
    dones = []
    for a in [0, 4, 0]:
        td = env.step(td.set("action", torch.tensor([a])))["next"]
        dones.append(td["done"].item())
    assert dones == [False, False, True]
    assert td["truncated"].item() and not td["terminated"].item() and td["reward"].item() == 0.0


def test_partial_reset_keeps_other_robots() -> None:
    env = RatLabEnv(batch_size=3, seed=1)
    env.reset()
    before = env._pos.clone()
    env.reset(TensorDict(_reset=torch.tensor([[False], [True], [False]]), batch_size=[3]))
    assert torch.equal(env._pos[[0, 2]], before[[0, 2]])
    assert not torch.equal(env._pos[1], before[1])


def test_fixed_start_mode() -> None:
    env = RatLabEnv(batch_size=2, start_mode="fixed")
    td = env.reset()
    assert torch.allclose(td["pose"][:, :2], torch.tensor([[6.0, 6.0]] * 2))


def test_bad_arguments_name_the_value() -> None:
    with pytest.raises(ValueError, match="batch_size must be a positive.*got 0"):
        RatLabEnv(batch_size=0)
    with pytest.raises(ValueError, match="unknown world layout 'nowhere'"):
        RatLabEnv(world="nowhere")
    with pytest.raises(ValueError, match="start_mode.*'middle'"):
        RatLabEnv(start_mode="middle")
    env = RatLabEnv(batch_size=2)
    td = env.reset()
    with pytest.raises(ValueError, match=r"integer in \[0, 7\].*9"):
        env.step(td.set("action", torch.tensor([0, 9])))


def test_gymnasium_registration() -> None:
    env = gymnasium.make("navhrl/RatLab-v0")
    obs, info = env.reset(seed=3)
    assert obs.shape == (40, 320, 3) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    obs2, reward, terminated, truncated, info = env.step(2)
    assert isinstance(reward, float) and info["pose"].shape == (3,)
    obs_again, _ = env.reset(seed=3)
    assert np.array_equal(obs, obs_again)
    with pytest.raises(ValueError, match="action must be an integer"):
        env.step(11)
