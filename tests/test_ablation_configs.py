"""The ablation files (conf/ablation/): each is the default recipe minus one of its changes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from navhrl.cli import compose_config

ABLATIONS = sorted(p.stem for p in (Path(__file__).parents[1] / "conf" / "ablation").glob("*.yaml"))


def _agent(overrides: list[str]) -> dict:
    cfg = compose_config(overrides)
    return OmegaConf.to_container(cfg.agent, resolve=True, enum_to_str=True)


def test_there_are_ablations() -> None:
    assert {"no_hindsight", "no_action_repeat", "all_subgoals"} <= set(ABLATIONS)


@pytest.mark.parametrize("name", ABLATIONS)
def test_an_ablation_changes_exactly_its_own_settings_of_the_default_recipe(name) -> None:
    path = Path(__file__).parents[1] / "conf" / "ablation" / f"{name}.yaml"
    own = yaml.safe_load(path.read_text())
    default, ablated = _agent([]), _agent([f"ablation={name}"])
    changed = {k: v for k, v in ablated.items() if v != default[k]}
    assert changed == own  # every setting it names differs from the recipe's, nothing else does
    # and it survives a paradigm (which sets the agent group) and another scale
    assert _agent([f"ablation={name}", "paradigm=hrl6", "experiment=paper"]).items() >= own.items()
