"""The Hydra app: configs compose, typos fail loudly, the main job runs end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from navhrl.cli import CONFIG_DIR
from navhrl.config import layout_from_config, register_configs
from navhrl.envs import LAYOUTS
from navhrl.stages.common import cache_key

register_configs()

GEOMETRY = ("boundary", "walls", "boxes", "start", "target")


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.mark.parametrize(
    "world", sorted(p.stem for p in (Path(CONFIG_DIR) / "world").glob("*.yaml"))
)
def test_every_world_config_composes(world: str) -> None:
    cfg = _compose(f"world={world}")
    layout = layout_from_config(cfg.world)
    assert layout.name == world


def test_a_world_keys_its_caches_by_its_geometry() -> None:
    """The paper world's caches keep their key (the geometry, as its config once spelled it out),
    and the same arena named or written out shares them; another arena does not."""
    named = _compose()
    assert cache_key(named, "world") == "e6af1e077544"
    layout = LAYOUTS["two_boxes"]
    spelled = [f"world.{k}={json.dumps(getattr(layout, k))}" for k in GEOMETRY]
    assert cache_key(_compose(*spelled), "world") == cache_key(named, "world")
    moved = _compose(f"world.target={json.dumps([50.0, 34.0])}")
    assert cache_key(moved, "world") != cache_key(named, "world")


def test_paper_numbers_are_the_paper_experiment() -> None:
    cfg = _compose("experiment=paper")
    assert cfg.explore.turning_frames == 8000 and cfg.explore.forward_frames == 10000
    assert cfg.camera.width == 320 and cfg.camera.height == 40 and cfg.camera.fov_h == 320
    assert cfg.env.step_size == 0.2 and cfg.env.max_steps == 1000


def test_config_typo_is_an_error() -> None:
    with pytest.raises(Exception, match="turnig_frames"):
        _compose("explore.turnig_frames=10")


def test_unknown_world_is_an_error() -> None:
    with pytest.raises(Exception, match="moon"):
        _compose("world=moon")


def test_custom_layout_from_overrides() -> None:
    cfg = _compose("world=rectangle", "world.boxes=[[10,10,20,20]]")
    assert layout_from_config(cfg.world).boxes == ((10.0, 10.0, 20.0, 20.0),)
    cfg = _compose("world=rectangle", "world.layout=mars")
    with pytest.raises(ValueError, match="unknown world layout 'mars'"):
        layout_from_config(cfg.world)


def test_explore_stage_smoke_run(tmp_path) -> None:
    """`navhrl stage=explore debug=smoke` writes Figure 4, the panorama and the dataset; a rerun
    reuses it."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    args = [sys.executable, "-m", "navhrl.cli", "stage=explore", "debug=smoke",
            "tracking=disabled", f"paths.cache_dir={tmp_path}/cache"]  # fmt: skip
    for run in ("first", "second"):
        out = tmp_path / run
        subprocess.run([*args, f"hydra.run.dir={out}"], check=True, env=env, capture_output=True)
        summary = json.loads((out / "summary.json").read_text())
        assert (out / "figure4.png").stat().st_size > 10_000
        assert (out / "panorama.png").is_file()
        assert summary["counts"] == {"turning": 200, "forward": 200, "random_walk": 100}
        assert summary["cache_hit"] == (run == "second")
        cfg = OmegaConf.load(out / ".hydra" / "config.yaml")
        assert cfg.explore.turning_frames == 200


def test_cells_and_maps_stages_smoke_run(tmp_path) -> None:
    """`navhrl stage=maps debug=smoke` trains the cell networks once, fits both maps, and writes
    Figures 5-7 with their metrics; the cells stage afterwards reuses the cached networks."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    base = [sys.executable, "-m", "navhrl.cli", "debug=smoke", "tracking=disabled",
            f"paths.cache_dir={tmp_path}/cache"]  # fmt: skip
    maps_dir, cells_dir = tmp_path / "maps", tmp_path / "cells"
    subprocess.run([*base, "stage=maps", f"hydra.run.dir={maps_dir}"], check=True, env=env,
                   capture_output=True)  # fmt: skip
    summary = json.loads((maps_dir / "summary.json").read_text())
    assert summary["metrics"]["pc_gwr"]["nodes"] == 6
    assert summary["metrics"]["hd_gwr"]["nodes"] == 8
    assert (maps_dir / "figure7.png").stat().st_size > 10_000
    subprocess.run([*base, "stage=cells", f"hydra.run.dir={cells_dir}"], check=True, env=env,
                   capture_output=True)  # fmt: skip
    summary = json.loads((cells_dir / "summary.json").read_text())
    assert summary["training"] == {}  # loaded from the cache, not retrained
    for name in ("place_cells", "hd_cells", "baseline"):
        assert (
            0 < summary["metrics"][name]["H_dir_median"] <= summary["metrics"]["H_dir_max"] + 1e-6
        )
    assert (cells_dir / "figure5.png").is_file() and (cells_dir / "figure6.png").is_file()


def test_cache_key_ignores_analysis_settings() -> None:
    from navhrl.stages.common import cache_key

    base = cache_key(_compose(), "world", "camera", "explore", "encoder")
    assert cache_key(_compose("encoder.analysis.spacing=7"), "world", "camera", "explore",
                     "encoder") == base  # fmt: skip
    assert cache_key(_compose("encoder.hd_cells=40"), "world", "camera", "explore",
                     "encoder") != base  # fmt: skip


def test_cache_key_leaves_out_options_at_their_neutral_value() -> None:
    """Options added later (``NEUTRAL``) at the value that reproduces the old behaviour do not
    change the key, so caches and checkpoints made before them stay valid; other values do."""
    from omegaconf import OmegaConf

    from navhrl.stages.common import NEUTRAL, cache_key

    cfg = _compose()
    base = cache_key(cfg, "world", "camera", "explore")
    without = OmegaConf.to_container(cfg, resolve=True)
    del without["camera"]["wall_landmarks"]
    assert ("camera", "wall_landmarks") in NEUTRAL
    assert cache_key(OmegaConf.create(without), "world", "camera", "explore") == base
    assert cache_key(_compose("camera.wall_landmarks=0.5"), "world", "camera", "explore") != base
    enc = cache_key(cfg, "encoder")
    del without["encoder"]["place_sequences"]
    assert cache_key(OmegaConf.create(without), "encoder") == enc
    assert cache_key(_compose("encoder.place_sequences=robot"), "encoder") != enc


def test_hd_only_options_change_the_encoder_key_but_not_the_agent_folder() -> None:
    """``encoder.hd_pairs`` retrains the HD network (new encoder and map caches) but the agent,
    which reads only the place cells and the PC-GWR, keeps its checkpoints."""
    from navhrl.stages.common import HD_ONLY, cache_key
    from navhrl.stages.navigate import agent_folder

    groups = ("world", "camera", "explore", "encoder")
    for agent in ("hrl", "ddqn"):
        default = _compose(f"agent={agent}")
        other = _compose(f"agent={agent}", "encoder.hd_pairs=all")  # laptop: consecutive
        assert cache_key(default, *groups) != cache_key(other, *groups)
        assert agent_folder(default) == agent_folder(other)
        fewer = _compose(f"agent={agent}", "encoder.hd_cells=40")  # an older HD option: kept
        assert agent_folder(fewer) != agent_folder(default)
        projected = _compose(f"agent={agent}", "map.hd_projection=2")
        assert agent_folder(projected) == agent_folder(default)
        maps = (*groups, "map")
        assert cache_key(projected, *maps, ignore=HD_ONLY) == cache_key(
            default, *maps, ignore=HD_ONLY
        )
        assert cache_key(projected, *maps) != cache_key(default, *maps)


def test_the_final_evaluation_size_does_not_retrain_the_agent() -> None:
    """``agent.final_eval_episodes`` shapes only the evaluation of a trained agent: the same
    agent folder (checkpoints are reused); ``agent.eval_episodes`` shapes the training-time
    curve: another folder."""
    from navhrl.stages.navigate import agent_folder

    default = _compose()
    assert agent_folder(_compose("agent.final_eval_episodes=7")) == agent_folder(default)
    assert agent_folder(_compose("agent.eval_episodes=7")) != agent_folder(default)
