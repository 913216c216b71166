"""Every bad setting is rejected at start-up, before any stage runs, with the key, the value and
what is allowed (issue 21)."""

from __future__ import annotations

import dataclasses
import enum
import os
import re
import subprocess
import sys
import typing
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from navhrl import choices
from navhrl.cli import CONFIG_DIR, compose_config
from navhrl.config import EnvConfig, NavhrlConfig
from navhrl.losses.ddqn import DISTANCES
from navhrl.modules.gwr import Activity
from navhrl.modules.sfa import PAIRS
from navhrl.modules.topological_map import NORMALISATIONS
from navhrl.pipeline import STAGES
from navhrl.stages.cells import SEQUENCE_KEYS
from navhrl.stages.common import cache_key
from navhrl.stages.maps import HD_FRAMES
from navhrl.tracking import MODES
from navhrl.validation import ConfigError, validate_config


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["debug=smoke"],
        ["experiment=paper"],
        ["agent=ddqn"],
        ["agent=paper"],
        ["paradigm=hrl6"],
        ["paradigm=hrl30"],
        ["paradigm=ddqn"],
        ["experiment=paper_comparison"],
        ["experiment=laptop_comparison"],
        ["world=l_room"],
        ["world=t_maze"],
        ["world=rectangle"],
        ["world.start=[0.6,6]"],
        [
            "world.layout=custom",
            "world.boundary=[[0,0],[30,0],[30,30],[0,30]]",
            "world.boxes=[[10,10,15,15]]",
            "world.target=[25,25]",
        ],
    ],
)
def test_good_settings_pass(overrides) -> None:
    validate_config(compose_config(overrides))


BAD = [
    (["+agent.typo=1"], "agent.typo", "not a setting of agent"),
    (["+agent.high.lrr=1"], "agent.high.lrr", "did you mean 'lr'"),
    (["+env.batch_size=1"], "env.batch_size", "not a setting of env"),
    (["agent.episodes=-5"], "agent.episodes=-5", "an integer >= 0"),
    (["agent.checkpoint_every=0"], "agent.checkpoint_every=0", "an integer >= 1"),
    (["agent.eval_every=0"], "agent.eval_every=0", "an integer >= 1"),
    (["agent.eval_episodes=0"], "agent.eval_episodes=0", "an integer >= 1"),
    (["agent.gamma=0"], "agent.gamma=0.0", r"a number in \(0, 1\]"),
    (["agent.gamma=1.5"], "agent.gamma=1.5", r"a number in \(0, 1\]"),
    (["agent.low.batch_size=9000"], "agent.low.batch_size=9000", "at most agent.low.buffer_size"),
    (["map.nodes=1"], "map.nodes=1", r"an integer >= 2 \(the PC-GWR.s n_nodes must be >= 2, got 1"),
    (["env.body_radius=0"], "env.body_radius=0.0", "a number > 0"),
    (["agent.place_filter=-1"], "agent.place_filter=-1", "an integer >= 0"),
    (["agent.place_filter_floor=1"], "agent.place_filter_floor=1.0", r"a number in \[0, 1\)"),
    (["device=tpu"], "device='tpu'", "cpu, cuda"),
    (
        ["agent.pipelined_learning=true", "device=cuda"],
        "agent.pipelined_learning=True",
        "a CPU trainer under Linux",
    ),
    (["explore.turning_frames=3"], "explore.turning_frames=3", "at least 33 frames"),
    (["debug=smoke", "explore.forward_frames=5"], "explore.forward_frames=5", "at least 9 frames"),
    (["explore.random_walk_frames=0"], "explore.random_walk_frames=0", "baseline network"),
    (["world.start=[0.3,6]"], r"world.start=\[0.3, 6.0\]", "farther than env.body_radius=0.5"),
    (["world.start=[20,20]"], r"world.start=\[20.0, 20.0\]", "inside the obstacle"),
    (["world.target=[70,20]"], r"world.target=\[70.0, 20.0\]", "inside the arena"),
    (["world.start=[6,6,6]"], "world.start", r"a position \[x, y\]"),
    (["+map.hd_gwr.h_TT=0.2"], "map.hd_gwr.h_TT=0.2", "a constant of map.gwr: h_T"),
    (["encoder.layers.0.grid=[60,9]"], "encoder.layers", "LayerSpec|grid|field"),
    (
        ["world.layout=custom", "world.boundary=[[0,0],[30,0],[30,30],[0,30]]", "world.boxes=[]"],
        r"world.target=\[54.0, 34.0\]",
        "inside the arena",
    ),
]


@pytest.mark.parametrize(("overrides", "key", "allowed"), BAD, ids=[b[1] for b in BAD])
def test_bad_setting_is_named_with_what_is_allowed(overrides, key, allowed) -> None:
    cfg = compose_config(overrides)
    with pytest.raises(ConfigError, match=rf"^{key}.* is not allowed: .*{allowed}"):
        validate_config(cfg)


def _choice_keys(schema: type = NavhrlConfig, prefix: str = "") -> Iterator[tuple[str, type]]:
    """Every setting of the schema typed by an enum, as ``(dotted key, enum)``."""
    for f in dataclasses.fields(schema):
        kind = typing.get_type_hints(schema)[f.name]
        if isinstance(kind, type) and issubclass(kind, enum.Enum):
            yield prefix + f.name, kind
        elif dataclasses.is_dataclass(kind):
            yield from _choice_keys(kind, f"{prefix}{f.name}.")


CHOICE_KEYS = sorted(_choice_keys())


def test_every_fixed_choice_is_an_enum_of_the_schema() -> None:
    keys = {k for k, _ in CHOICE_KEYS}
    assert {
        "stage",
        "agent.kind",
        "agent.loss_function",
        "map.gwr.activity",
        "tracking.mode",
    } <= keys
    assert {kind.__name__ for _, kind in CHOICE_KEYS} == set(choices.__all__)  # each one used
    for _, kind in CHOICE_KEYS:  # OmegaConf reads a YAML string by name, code compares values
        assert all(m.name == m.value for m in kind)


@pytest.mark.parametrize(("key", "kind"), CHOICE_KEYS, ids=[k for k, _ in CHOICE_KEYS])
def test_a_value_outside_a_settings_choices_fails_composition(key, kind) -> None:
    override = f"{key}=bogus"
    with pytest.raises(ConfigCompositionException, match=re.escape(override)) as err:
        compose_config([override])
    cause = str(err.value.__cause__)
    expected = ", ".join(m.value for m in kind)
    assert f"Invalid value 'bogus', expected one of [{expected}]" in cause
    assert f"full_key: {key}" in cause


def test_the_choices_are_the_values_the_code_accepts() -> None:
    """Each enum lists what the module behind it accepts, so no value passes composition and
    then fails mid-pipeline."""
    assert set(choices.LossFunction) == set(DISTANCES)
    assert set(choices.TrackingMode) == set(MODES)
    assert set(choices.Stage) == set(STAGES)
    assert set(choices.MapNormalise) == set(NORMALISATIONS)
    assert set(choices.HdFrames) == set(HD_FRAMES)
    assert set(choices.PlaceSequences) == set(SEQUENCE_KEYS)
    assert set(choices.HdPairs) == set(PAIRS)
    assert set(choices.GWRActivity) == set(typing.get_args(Activity))


@pytest.mark.parametrize(
    "overrides", [[], ["agent=ddqn"], ["experiment=paper", "encoder.place_model=pca"]]
)
def test_cache_keys_read_the_choices_as_plain_strings(overrides) -> None:
    cfg = compose_config(overrides)
    assert cfg.agent.kind in ("hrl", "ddqn") and {"hrl": 0, "ddqn": 1}[cfg.agent.kind] >= 0
    plain = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True, enum_to_str=True))
    assert isinstance(plain.agent.kind, str) and not isinstance(plain.agent.kind, enum.Enum)
    for group in ("world", "camera", "explore", "encoder", "map", "env", "agent"):
        assert cache_key(cfg, group) == cache_key(plain, group), group


def test_every_default_lives_in_the_schema() -> None:
    """One source for every default: the schema (navhrl/config/). The default group files set
    no key, config.yaml only binds the agent's seed to the global one, and at the paper's sizes
    (``experiment=paper``) the composed config is exactly the schema's defaults; the paper
    world's file only names its layout (navhrl/envs/layouts.py)."""
    conf = Path(CONFIG_DIR)
    for name in ("agent/hrl", "encoder/ratlab", "map/paper", "explore/paper", "tracking/offline"):
        assert not OmegaConf.load(conf / f"{name}.yaml"), name
    top = OmegaConf.load(conf / "config.yaml")
    assert set(top) == {"defaults", "agent", "hydra"} and set(top.agent) == {"seed"}
    cfg = compose_config(["experiment=paper", "seed=3"])
    assert cfg.agent.seed == 3
    for group, kind in typing.get_type_hints(NavhrlConfig).items():
        if not dataclasses.is_dataclass(kind):
            want = 3 if group == "seed" else NavhrlConfig.__dataclass_fields__[group].default
            assert cfg[group] == want, group
        else:
            schema = OmegaConf.create({"explore": cfg.explore, group: OmegaConf.structured(kind)})
            if group == "agent":
                schema.agent.seed = 3
            want = OmegaConf.to_container(schema, resolve=True, enum_to_str=True)[group]
            assert OmegaConf.to_container(cfg[group], resolve=True, enum_to_str=True) == want, group


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="device='cuda' is not allowed: cpu: this machine has no"):
        validate_config(compose_config(["device=cuda"]))


def test_dead_env_keys_are_gone() -> None:
    cfg = compose_config([])
    assert "batch_size" not in cfg.env and "start_mode" not in cfg.env
    assert not {"batch_size", "start_mode"} & set(EnvConfig.__dataclass_fields__)


def test_the_app_fails_before_any_stage_runs(tmp_path) -> None:
    cache, run = tmp_path / "cache", tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "navhrl.cli",
        "+agent.typo=1",
        "threads=1",
        f"paths.cache_dir={cache}",
        f"hydra.run.dir={run}",
        "tracking=disabled",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode != 0
    assert "agent.typo=1 is not allowed: not a setting of agent" in out.stderr
    assert not cache.exists()  # no stage ran: nothing cached
    made = {p.name for p in run.iterdir()} if run.exists() else set()
    assert not made & {"explore", "cells", "maps", "summary.json", "pipeline.json"}


def test_the_start_up_checks_run_without_torch() -> None:
    """What the app imports before it rejects a setting is light (Hydra, gymnasium, the
    schema, plain-Python geometry): a bad world or range fails before torch loads (only the
    encoder's check, the last, builds a network)."""
    code = (
        "import sys\n"
        "from navhrl.cli import compose_config\n"
        "from navhrl.validation import ConfigError, validate_config\n"
        "for bad in (['world.start=[0.3,6]'], ['agent.gamma=2'], ['world.target=[22,19]']):\n"
        "    try:\n"
        "        validate_config(compose_config(bad))\n"
        "    except ConfigError:\n"
        "        pass\n"
        "    else:\n"
        "        raise SystemExit(f'{bad} passed')\n"
        "print(sorted(m for m in ('torch', 'tensordict', 'torchrl') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_errors_survive_a_launcher_process_boundary() -> None:
    """A sweep's launcher (joblib, submitit) pickles a job's exception to report it."""
    import pickle

    from navhrl.checkpoints import NoIntactCheckpointError
    from navhrl.io import DamagedFileError

    for err in (
        ConfigError("map.nodes", 1, "an integer >= 2"),
        DamagedFileError("/cache/x.memmap", "has 0 bytes", "delete it"),
        NoIntactCheckpointError("/cache/ckpts", "holds no intact checkpoint", "move it away"),
    ):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)


#: the agent settings an experiment file may change: the run's length and sizes, and its
#: schedules relative to them (the recipe itself is the preset's)
EXPERIMENT_AGENT_KEYS = {
    "episodes", "cache_spacing", "phase1_episodes", "eval_every", "checkpoint_every",
    "high.eps_anneal_episodes", "low.eps_anneal_episodes", "low.update_scale",
}  # fmt: skip


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.parametrize("agent", ["hrl", "paper", "ddqn"])
def test_the_laptop_experiment_keeps_each_presets_recipe(agent: str) -> None:
    """``experiment=laptop`` changes the run's sizes and schedules only: every other agent
    setting is the preset's, whichever preset; its update schedule is a fraction of the preset's
    (``low.update_scale``), so ``agent=paper`` keeps one update of 32 per step, scaled."""
    laptop, paper = (
        _flat(OmegaConf.to_container(compose_config(o).agent, resolve=True, enum_to_str=True))
        for o in ([f"agent={agent}"], [f"agent={agent}", "experiment=paper"])
    )
    changed = {k for k in paper if laptop[k] != paper[k]}
    assert changed <= EXPERIMENT_AGENT_KEYS, changed - EXPERIMENT_AGENT_KEYS
    assert laptop["low.updates_per_transition"] == paper["low.updates_per_transition"]
    assert laptop["low.update_scale"] == 0.25 and paper["low.update_scale"] == 1.0
