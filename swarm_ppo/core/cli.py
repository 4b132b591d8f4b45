"""Shared entry-point plumbing: Hydra composition with one-line errors for bad input.

Hydra reports a bad override over several lines; `hydra_entry` first composes the config itself
(the same composition Hydra does) so that a misspelt key, a wrong type or an unknown group option
becomes one `error: ...` line naming the key and what is allowed, with exit status 2. Every override
is checked against the schema, `+key=value` too (Hydra would add an unknown key silently). An entry
point may check more before Hydra starts (`prepare`), so that bad input leaves no run directory
behind; a run directory Hydra made for a job that then failed is removed again if it holds nothing
but Hydra's own files.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from swarm_ppo.core.config import (
    CheckpointError,
    Config,
    ConfigError,
    DatasetError,
    TrainingError,
    register_configs,
    validate,
)

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "conf")
CONFIG_GROUPS = frozenset(p.name for p in Path(CONFIG_DIR).iterdir() if p.is_dir())  # experiment, model, ...
# The groups whose options may set any key (`# @package _global_`); an option of any other group (`compute=fast`)
# sets only the keys under the group's own name.
GLOBAL_GROUPS = frozenset({"experiment"})
_HYDRA_FLAGS = ("-m", "--multirun", "--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--version")
# A prepare hook: checks of one entry point on the validated config and the command line's overrides,
# before Hydra starts; returns Hydra overrides to add (such as the run directory).
Prepare = Callable[[Config, list[str], list[str]], list[str]]


class Stopped(Exception):
    """An entry point stopped early on a signal after saving its state. The message says where and how
    to continue; `code` is the exit status (128 + the signal number, as a shell reports it)."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def _allowed_keys(full_key: str) -> str:
    node: type = Config
    for part in full_key.split(".")[:-1]:
        fields = {f.name: f for f in dataclasses.fields(node)}
        if part not in fields or not dataclasses.is_dataclass(fields[part].default_factory):  # type: ignore[arg-type]
            return ""
        node = fields[part].default_factory  # type: ignore[assignment]
    return ", ".join(f.name for f in dataclasses.fields(node))


def _in_schema(key: str) -> bool:
    node: type = Config
    *parents, leaf = key.split(".")
    for part in parents:
        field = next((f for f in dataclasses.fields(node) if f.name == part), None)
        if field is None or not dataclasses.is_dataclass(field.default_factory):  # type: ignore[arg-type]
            return False
        node = field.default_factory  # type: ignore[assignment]
    return any(f.name == leaf for f in dataclasses.fields(node))


def _is_hydra_key(key: str) -> bool:
    return key == "hydra" or key.startswith(("hydra.", "hydra/"))


def check_keys(overrides: list[str]) -> None:
    """Every override names a key of the schema or a config group, whether it is written `key=`, `+key=`,
    `++key=` or `~key`; Hydra's own keys and groups (`hydra.*`, `hydra/launcher=...`) pass."""
    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.key_or_group
        if _is_hydra_key(key) or key in CONFIG_GROUPS or _in_schema(key):
            continue
        allowed = _allowed_keys(key)
        raise ConfigError(f"unknown config key {key!r}" + (f"; allowed here: {allowed}" if allowed else ""))


def given_keys(overrides: list[str]) -> set[str] | None:
    """The dotted keys an override list sets (a group option, `compute=fast`, sets the group's key), or None
    when it selects an option of a global group (`experiment=exp1`), which sets keys no list names."""
    keys = set()
    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.key_or_group
        if _is_hydra_key(key):
            continue
        if key in GLOBAL_GROUPS:
            return None
        keys.add(key)
    return keys


def compose_config(overrides: list[str]) -> Config:
    """The validated config that conf/config.yaml and `overrides` compose to, as an entry point runs it.
    A bad override raises one ConfigError naming the key and what is allowed."""
    from hydra.core.global_hydra import GlobalHydra

    try:
        check_keys(overrides)
        if GlobalHydra.instance().is_initialized():  # inside a Hydra app: its search path holds conf/
            return validate(compose("config", overrides=overrides))
        with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
            return validate(compose("config", overrides=overrides))
    except (HydraException, OmegaConfBaseException) as exc:
        raise ConfigError(describe(exc)) from None


def hydra_value(value: str) -> str:
    """`value` as one Hydra override value: quoted unless it is plain (paths with spaces, commas, ...)."""
    return value if re.fullmatch(r"[\w./${}:%-]+", value) else "'" + value.replace("'", r"\'") + "'"


def describe(exc: BaseException) -> str:
    """One line naming the key (or file) and what is allowed."""
    cause = exc.__cause__ if isinstance(exc.__cause__, OmegaConfBaseException) else exc
    if isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None):
        key = cause.full_key
        msg = (getattr(cause, "msg", None) or str(cause)).strip().splitlines()[0]
        if isinstance(cause, ConfigAttributeError | ConfigKeyError):
            allowed = _allowed_keys(key)
            return f"unknown config key {key!r}" + (f"; allowed here: {allowed}" if allowed else "")
        return f"{key}: {msg}"
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if isinstance(exc, MissingConfigException) and "Available options" in str(exc):
        start = next(i for i, line in enumerate(lines) if line.startswith("Available options"))
        options = [line for line in lines[start + 1:] if not line.startswith(("Config search path", "provider="))]
        return f"{lines[0]}; choose one of {', '.join(options)}"
    return lines[0] if lines else type(exc).__name__


def _fail(exc: BaseException) -> None:
    print(f"error: {describe(exc)}", file=sys.stderr)
    sys.exit(2)


def unwritable(target: str | os.PathLike) -> str | None:
    """Why the directory `target` cannot be created or written, or None if it can. Tries it for real
    (a temporary directory in the nearest existing ancestor): permission bits do not stop root, and
    some file systems (/proc) refuse writes whatever they say."""
    target = path = Path(target).absolute()
    while not path.exists():
        path = path.parent
    if not path.is_dir():
        return "not a directory" if path == target else f"cannot be created under {path} (not a directory)"
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".probe.", dir=path))
    except OSError as exc:
        why = exc.strerror or str(exc)
        return f"not writable ({why})" if path == target else f"cannot be created under {path} (not writable: {why})"
    return None


def check_output_dir(argv: list[str]) -> None:
    """Hydra creates the run directory before our code runs: refuse one that cannot be created."""
    given = [a.split("=", 1)[1] for a in argv if a.startswith(("hydra.run.dir=", "hydra.sweep.dir="))]
    for target in given or ["."]:
        reason = unwritable(target.strip("'"))
        if reason:
            print(f"error: output directory {target}: {reason}", file=sys.stderr)
            sys.exit(2)


def precheck(argv: list[str], prepare: Prepare | None = None) -> list[str]:
    """Compose and validate the config for a single run and run the entry point's own checks; exit with
    one line on any error. Returns the Hydra overrides `prepare` adds."""
    try:
        check_keys([a for a in argv if not a.startswith("-") and ("=" in a or a.startswith("~"))])
    except (HydraException, ConfigError) as exc:
        _fail(exc)
    if any(a in _HYDRA_FLAGS or a.startswith("--") for a in argv):
        check_output_dir(argv)
        return []  # Hydra's own modes (multirun sweeps, --cfg, ...) report through Hydra
    overrides = [a for a in argv if not _is_hydra_key(a.lstrip("+~"))]
    try:
        with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
            config = validate(compose("config", overrides=overrides))
        extra = prepare(config, overrides, argv) if prepare else []
    except (HydraException, OmegaConfBaseException, ConfigError, CheckpointError, DatasetError, TrainingError,
            OSError) as exc:
        _fail(exc)
    check_output_dir([*argv, *extra])
    return extra


def _discard_hydra_dir() -> None:
    """Remove the run directory Hydra made for a job that failed, if it holds only Hydra's own files
    (its config record and the job's log), and the folders above it that are left empty, up to the
    working directory."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    own = {hc.output_subdir, f"{hc.job.name}.log"}
    if not hc.output_subdir or not out.is_dir() or any(p.name not in own for p in out.iterdir()):
        return
    shutil.rmtree(out)
    cwd = Path.cwd()
    for parent in out.parents:
        if parent == cwd or cwd not in parent.parents:
            break
        try:
            parent.rmdir()
        except OSError:  # not empty: someone else's runs
            break


def hydra_entry(task: Callable[[DictConfig], object], prepare: Prepare | None = None) -> Callable[[], None]:
    """`main()` for a `python -m swarm_ppo.X` module: precheck (with `prepare`), then Hydra runs `task`."""
    @functools.wraps(task)
    def guarded(cfg: DictConfig):
        try:
            return task(cfg)
        except Stopped as exc:
            print(exc, file=sys.stderr)
            sys.exit(exc.code)
        except KeyboardInterrupt:
            _discard_hydra_dir()
            print("error: interrupted", file=sys.stderr)
            sys.exit(130)
        except (ConfigError, DatasetError, CheckpointError, TrainingError, OmegaConfBaseException, OSError) as exc:
            _discard_hydra_dir()
            _fail(exc)

    def main() -> None:
        try:
            extra = precheck(sys.argv[1:], prepare)
            sys.argv = [sys.argv[0], *sys.argv[1:], *extra]
            hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")(guarded)()
        except KeyboardInterrupt:  # before Hydra ran the task: nothing was written yet
            print("error: interrupted", file=sys.stderr)
            sys.exit(130)

    return main


register_configs()
