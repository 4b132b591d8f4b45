"""Checkpoints: atomic writes, safe loads (`weights_only=True`: no code runs on load), config checks.

File layout: a magic line, the SHA-256 of the payload as a hex line, then the payload written by
`torch.save`. The checksum catches truncation and flipped bytes anywhere before torch reads a byte.
"""

from __future__ import annotations

import copy
import hashlib
import io
import logging
import os
from collections.abc import Collection
from pathlib import Path

import torch

from swarm_ppo.core.atomic import atomic_write
from swarm_ppo.core.config import CheckpointError, dotted_leaves

log = logging.getLogger(__name__)

FORMAT = "swarm_ppo.checkpoint"  # a file format name, written into every checkpoint: it never moves
VERSION = 2
MAGIC = b"swarm_ppo.checkpoint v2\n"
LATEST = "latest.pt"
# Keys that must agree between a checkpoint and the run that loads it: the network's shapes and the
# meaning of its inputs and outputs depend on them.
POLICY_KEYS = ("data.size", "env.moves", "env.obs", "env.ego_radius", "env.ego_flow", "model.kernel_size",
               "model.conv_channels", "model.feature_dim", "model.head_dim", "model.value_head")
# An env.obs=ego network sees one fixed-size view per particle and pools over the particles, never the whole map:
# it runs on maps of any size and shape (issue 21). The grid observations' Linear layer fixes the map size.
EGO_MAY_CHANGE = ("data.size",)
# Keys that change what the ego views show without changing the network: a policy may be run with other values
# (issue 21 evaluates a policy trained on D priced at 10 per collision with the free-path field), but silently
# showing it another field than it learned from is a trap, so a difference is logged.
VIEW_FIELD_KEYS = ("env.potential_collision_cost",)
# The config group of how the network and the update compute, not what (ComputeConfig): a resume or an
# evaluation may pick any of its keys afresh.
COMPUTE = "compute."
# What may change when a run is resumed: how long it runs, how it logs, where and how it computes. Everything
# else (maps, reward, PPO values, seed) must match, or the "same run" would silently be another.
RESUME_MAY_CHANGE = ("ppo.total_episodes", COMPUTE, "logger.", "device", "torch_threads", "resume", "experiment")
# Keys training never reads (where `generate` writes, how to evaluate, the label of the run): they never
# count as a mismatch, and a resume keeps the run's own values.
NOT_READ_BY_TRAINING = ("data.out", "data.overwrite", "eval.", "imitate.", "experiment_name")
# Levers whose only result was negative left the code (docs/paper.md, "Keys that left"); a checkpoint saved before
# then stores them. At the value that meant "off" they are dropped; a checkpoint that used one is refused with the
# commit that still runs it.
REMOVED_KEYS = {"env.potential": "sum", "env.ego_position": False, "env.ego_swarm": False, "env.ego_others": False,
                "model.ego_actor": "pooled", "ppo.init_kl_coef": 0.0, "ppo.clip_value_loss": False,
                "imitate.expert": "oracle"}
REMOVED_AT = "62b96b5"  # the last commit with every key of REMOVED_KEYS


def save(state: dict, *paths: str | os.PathLike) -> None:
    """Serialise once, then write each path atomically (a crash leaves every old file whole)."""
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **state}, buffer)
    payload = buffer.getvalue()
    header = MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n"
    for path in paths:
        with atomic_write(path) as fh:
            fh.write(header)
            fh.write(payload)


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint file, or a run directory (its checkpoints/latest.pt)."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoints" / LATEST if (path / "checkpoints").is_dir() else path / LATEST
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    return path


def load(path: str | os.PathLike) -> dict:
    path = resolve(path)
    raw = path.read_bytes()
    if not raw.startswith(MAGIC):
        raise CheckpointError(f"checkpoint {path}: not a {FORMAT} v{VERSION} file")
    digest, _, payload = raw[len(MAGIC):].partition(b"\n")
    if hashlib.sha256(payload).hexdigest().encode() != digest:
        raise CheckpointError(f"checkpoint {path}: checksum mismatch, the file is truncated or corrupted")
    try:
        state = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except Exception as exc:  # pickles that would run code are refused here
        raise CheckpointError(f"checkpoint {path}: unreadable ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
                              "only tensors and plain containers are accepted") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a {FORMAT} file")
    if state.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: version {state.get('version')} is not supported (reads {VERSION})")
    used = {key: value for key, value in dotted_leaves(state.get("config", {})).items()
            if key in REMOVED_KEYS and value != REMOVED_KEYS[key]}
    if used:
        raise CheckpointError(f"checkpoint {path}: trained with {', '.join(f'{k}={v}' for k, v in used.items())}, "
                              f"a lever removed after its negative result; run it with `git checkout {REMOVED_AT}`")
    return state


def _get(config: dict, dotted: str):
    node = config
    for part in dotted.split("."):
        node = node[part]
    return node


def saved_config(state: dict) -> dict:
    """The checkpoint's config over today's defaults, so keys added since it was written read as
    their defaults (which reproduce the behaviour it was trained with)."""
    import dataclasses

    from swarm_ppo.core.config import Config

    def merge(base: dict, saved: dict) -> dict:
        return {k: merge(v, saved.get(k, {})) if isinstance(v, dict) else saved.get(k, v) for k, v in base.items()}

    return merge(dataclasses.asdict(Config()), state["config"])


def _set(config: dict, dotted: str, value) -> None:
    *parents, leaf = dotted.split(".")
    for part in parents:
        config = config[part]
    config[leaf] = value


def resume_config(state: dict, config: dict, path: str | os.PathLike, given: Collection[str] | None = None) -> dict:
    """The config a resume continues with: the checkpoint's own, with the RESUME_MAY_CHANGE keys the user gave.

    `given`: the dotted keys the user set (a key covers the keys under it); None: every key of `config`
    counts as given, as when a whole config is passed. A given key outside RESUME_MAY_CHANGE and
    NOT_READ_BY_TRAINING must equal the run's value, else the resume is refused listing every mismatch."""
    saved = saved_config(state)
    merged = copy.deepcopy(saved)
    mismatches = []
    for key in dotted_leaves(config):
        if key.startswith(NOT_READ_BY_TRAINING) or not (given is None or any(
                key == k or key.startswith(f"{k}.") for k in given)):
            continue
        if key.startswith(RESUME_MAY_CHANGE):
            _set(merged, key, _get(config, key))
        elif _get(config, key) != _get(saved, key):
            mismatches.append(f"{key}: checkpoint {_get(saved, key)} vs run {_get(config, key)}")
    if mismatches:
        may = ", ".join(k + "*" if k.endswith(".") else k for k in RESUME_MAY_CHANGE
                        if k not in ("resume", "experiment"))
        raise CheckpointError(f"checkpoint {path}: incompatible config ({'; '.join(mismatches)}); a resume continues "
                              f"the run's saved config and may change only {may}")
    return merged


def check_compatible(state: dict, config: dict, path: str | os.PathLike, keys: tuple[str, ...], hint: str = "") -> None:
    """Refuse a checkpoint whose config differs in `keys`, listing every mismatch (and `hint`, if given)."""
    saved = saved_config(state)
    mismatches = [f"{key}: checkpoint {_get(saved, key)} vs run {_get(config, key)}"
                  for key in keys if _get(saved, key) != _get(config, key)]
    if mismatches:
        raise CheckpointError(f"checkpoint {path}: incompatible config ({'; '.join(mismatches)}){hint}")


def load_policy(path: str | os.PathLike, config: dict, device: str | torch.device = "cpu"):
    """The trained network of a checkpoint, checked against the run `config` (a plain dict) that will
    feed it observations; the particle count may differ (the network never sees it directly), and so may the map
    size of an env.obs=ego network (EGO_MAY_CHANGE)."""
    from swarm_ppo.core.config import ComputeConfig, EnvConfig, ModelConfig
    from swarm_ppo.core.moves import move_set
    from swarm_ppo.learn import model as network

    state = load(path)
    saved = saved_config(state)
    if saved["env"]["obs"] == "ego":
        check_compatible(state, config, resolve(path), tuple(k for k in POLICY_KEYS if k not in EGO_MAY_CHANGE))
    else:
        check_compatible(state, config, resolve(path), POLICY_KEYS,
                         f"; a network of env.obs={saved['env']['obs']} reads the whole map and runs only on maps of "
                         f"its data.size (env.obs=ego networks run on any size)")
    if saved["env"]["obs"] == "ego" and saved["env"]["ego_field"]:
        given = dotted_leaves(config)
        for key in VIEW_FIELD_KEYS:
            if key in given and given[key] != _get(saved, key):
                log.warning("%s: %s is %s here but %s in training: its views show another cost-to-go field than the "
                            "one it learned from", resolve(path), key, given[key], _get(saved, key))
    if (saved["ppo"]["stack_descend"] and not state.get("imitated")
            and not config.get("eval", {}).get("stack_descend", False)):
        # trained with the hand-off, the network never chose the moves of a stacked swarm: alone it stalls there
        log.warning("%s was trained with ppo.stack_descend (stacked swarms descend the field): it never learned to "
                    "move a stack; run it with eval.stack_descend=true", resolve(path))
    trained_target = saved["env"].get("target", "corner")
    run_target = config.get("env", {}).get("target", "corner")
    if saved["env"]["obs"] != "ego" and (trained_target == "corner") != (run_target == "corner"):
        raise CheckpointError(f"checkpoint {resolve(path)}: incompatible config (env.target: checkpoint "
                              f"{trained_target} vs run {run_target}); a network of env.obs={saved['env']['obs']} "
                              "reads a target channel exactly when its target is not the corner")
    # How the network computes (compute.*) is the caller's choice; what it computes is saved. A key
    # missing from the caller's config (one from before the key existed) takes the dataclass default.
    compute = ComputeConfig(**config.get("compute", {}))
    env_cfg = EnvConfig(obs=saved["env"]["obs"], ego_radius=saved["env"]["ego_radius"], target=trained_target,
                        ego_flow=saved["env"]["ego_flow"])
    model = network.build(ModelConfig(**saved["model"]), env_cfg, tuple(saved["data"]["size"]),
                          len(move_set(saved["env"]["moves"])), compute)
    model.load_state_dict(state["model"])
    return model.to(device).eval()


def save_policy(config: dict, model_state: dict, data_fingerprint: dict | None, out: str | os.PathLike,
                imitated: bool = False) -> None:
    """Write a policy file: a network's weights, the config it needs and its training maps' fingerprint (the
    held-out check), atomically. `load_policy` reads it like a checkpoint; it cannot be resumed from. `imitated`:
    fitted by `imitate`, so the config's ppo.* keys (the hand-off in training among them) never applied to it."""
    fingerprint = {} if data_fingerprint is None else {"data_fingerprint": data_fingerprint}
    save({"config": config, "model": model_state, **fingerprint, "policy_only": True,
          **({"imitated": True} if imitated else {})}, out)


def export_policy(source: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write the network of a run (or checkpoint) with the config it needs and its training-data fingerprint, and
    nothing else (no optimiser, env or RNG state): a small file for evaluation and figures that `load_policy`
    reads like a checkpoint. It cannot be resumed from."""
    state = load(source)
    save_policy(state["config"], state["model"], state.get("data_fingerprint"), out, bool(state.get("imitated")))
    return Path(out)
