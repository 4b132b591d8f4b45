"""`python -m swarm_ppo.generate experiment=exp1 [data.num_maps=...] [data.out=...]`: write a data set file.

An existing `data.out` is kept unless `data.overwrite=true`: runs that trained on it record its
fingerprint and would refuse to resume on the new maps.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from swarm_ppo.core.cli import hydra_entry
from swarm_ppo.core.config import Config, ConfigError, validate
from swarm_ppo.maps import dataset


def check_out(config: Config) -> None:
    """`data.out` must name a file, and one that does not exist unless `data.overwrite=true`."""
    out = Path(config.data.out)
    if out.is_dir():
        raise ConfigError(f"data.out={out} is a directory; name the data set file to write, e.g. "
                          f"data.out={out / 'maps.npz'}")
    if out.exists() and not config.data.overwrite:
        raise ConfigError(f"data.out={out} exists; set data.overwrite=true to replace it (runs trained on it then "
                          "refuse to resume)")


def generate(cfg: DictConfig) -> str:
    config = validate(cfg)
    check_out(config)
    if config.data.source or config.data.path:

        mapset = dataset.training_maps(config)
    else:
        mapset = dataset.generate(config.data, config.env, progress=config.logger.progress)
    out = dataset.save(mapset, config.data.out)
    print(f"wrote {mapset.num_maps} maps of {list(mapset.size)} to {out}")
    return str(out)


def prepare(config: Config, overrides: list[str], argv: list[str]) -> list[str]:
    check_out(config)  # before Hydra makes its run directory
    return []


main = hydra_entry(generate, prepare)

if __name__ == "__main__":
    main()
