"""The ``navhrl`` command: a Hydra app whose ``stage`` picks the pipeline step to run.

navhrl                                  # explore the default world (stage=explore)
navhrl world=l_room explore.seed=3      # another layout, another exploration
navhrl debug=smoke                      # everything tiny
navhrl --multirun explore.seed=0,1,2    # a sweep
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from navhrl.config import register_configs

__all__ = ["main", "CONFIG_DIR"]


def _config_dir() -> str:
    """``conf/`` of a source checkout (editable install), or the copy packaged in the wheel."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "conf", here / "conf"):
        if (candidate / "config.yaml").is_file():
            return str(candidate)
    raise FileNotFoundError(f"navhrl's conf/ folder was not found next to {here}")


CONFIG_DIR = _config_dir()
register_configs()


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> dict:
    """Run ``cfg.stage`` and return its summary (also written as JSON in the run folder)."""
    from navhrl.pipeline import run_stage

    return run_stage(cfg)


if __name__ == "__main__":
    main()
