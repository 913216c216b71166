"""The ``navhrl`` command: a Hydra app whose ``stage`` picks the pipeline step to run.

navhrl                                        # the whole pipeline at laptop scale (stage=all)
navhrl experiment=paper                       # ... at the paper's sizes
navhrl stage=cells                            # one stage (explore, cells, maps, navigate)
navhrl -m paradigm=hrl6,hrl14 seed=0,1        # a sweep (hydra/launcher=joblib: in parallel)
navhrl report outputs/multirun/<date>/<time>  # aggregate runs into one results page
navhrl debug=smoke                            # everything tiny
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from navhrl.config import register_configs

__all__ = ["entry", "main", "compose_config", "CONFIG_DIR"]


def _config_dir() -> str:
    """``conf/`` of a source checkout (editable install), or the copy packaged in the wheel."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "conf", here / "conf"):
        if (candidate / "config.yaml").is_file():
            return str(candidate)
    raise FileNotFoundError(f"navhrl's conf/ folder was not found next to {here}")


CONFIG_DIR = _config_dir()
register_configs()


def compose_config(overrides: list[str]) -> DictConfig:
    """The config ``navhrl <overrides>`` would run (composed without starting the app: for the
    diagnostic scripts)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> dict:
    """Check every setting (:func:`navhrl.validation.validate_config`), then run ``cfg.stage``
    and return its summary (also written as JSON in the run folder)."""
    from navhrl.validation import validate_config

    validate_config(cfg)
    from navhrl.pipeline import run_stage

    return run_stage(cfg)


def entry() -> None:
    """The console script: ``navhrl report ...`` aggregates runs, anything else is the app."""
    if len(sys.argv) > 1 and sys.argv[1] == "report":
        from navhrl.report import report_main

        report_main(sys.argv[2:])
        return
    main()


if __name__ == "__main__":
    entry()
