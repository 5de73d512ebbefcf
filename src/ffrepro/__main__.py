"""``python -m ffrepro``: compose the config (Hydra), validate it, run the job's stages."""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ffrepro.config import ConfigError, validate


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        validate(cfg)
    except ConfigError as err:
        print(f"ffrepro: invalid config: {err}", file=sys.stderr)
        sys.exit(2)
    if cfg.stage == "map":
        from ffrepro.stages import map as map_stage

        map_stage.run(cfg.env.map, Path(HydraConfig.get().runtime.output_dir))
        return
    from ffrepro.pipeline import run_job
    from ffrepro.sweep import report_on_demand

    try:
        report_on_demand(cfg) if cfg.stage == "report" else run_job(cfg)
    except FileNotFoundError as err:  # a stage run alone without what it reads
        print(f"ffrepro: {err}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
