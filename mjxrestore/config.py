"""Config schema, YAML loading, dotted overrides and sweep grids (OmegaConf structured configs).

Why OmegaConf rather than Hydra or ml_collections: OmegaConf gives typed schemas straight from the
dataclasses each component already defines (unknown keys and wrong types are errors at merge time),
YAML in and out, and dotted overrides, without taking over the program's entry point, working
directory or logging as Hydra does; ml_collections has no dataclass schema. The component dataclasses
stay plain Python so jitted code never sees OmegaConf objects: `load_config` returns dataclass
instances.

Each component owns its dataclass (`humanoid.mjcf.HumanoidConfig`, ...); this module assembles the root
schema. YAML files under configs/ are partial root configs (`humanoid: {contact_mode: floor}`), merged
left to right, then command-line overrides (`humanoid.timestep=0.005`).

Sweeps: an override whose value has top-level commas (`ppo.learning_rate=1e-4,3e-4`) is a grid axis;
`expand_grid` returns the cartesian product as one override list per run. A sweep file (YAML,
under experiments/) has `grid: {key: [values, ...]}` and optional `overrides: [key=value, ...]`.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import os
import pathlib
from typing import Any, Sequence

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf import errors as oc_errors

from mjxrestore.adaptation.config import AdaptConfig
from mjxrestore.correction.config import CorrectConfig, InbetweenConfig
from mjxrestore.env.config import EnvConfig
from mjxrestore.humanoid.mjcf import HumanoidConfig
from mjxrestore.outputs import atomic_write_text
from mjxrestore.rl.config import AMPConfig, PPOConfig, TrainConfig

REPO_CONFIG_DIR = pathlib.Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A config file or override is invalid; the message names the file or key."""


@dataclasses.dataclass
class MotionConfig:
    """How clips are imported: target fps and floor placement."""

    fps: float = 30.0          # every clip is resampled to this rate on import (0: keep source fps)
    ground_align: bool = True  # shift so that the soles touch the floor at contact

    def __post_init__(self):
        if self.fps < 0:
            raise ValueError(f"motion.fps must be >= 0 (0 keeps the source rate), got {self.fps}")


@dataclasses.dataclass
class Config:
    """Root config. Sections are added as components land (env, ppo, amp, adapt, ...)."""

    seed: int = 0
    out_dir: str = "runs"
    motion: MotionConfig = dataclasses.field(default_factory=MotionConfig)
    humanoid: HumanoidConfig = dataclasses.field(default_factory=HumanoidConfig)
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    amp: AMPConfig = dataclasses.field(default_factory=AMPConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    adapt: AdaptConfig = dataclasses.field(default_factory=AdaptConfig)
    correct: CorrectConfig = dataclasses.field(default_factory=CorrectConfig)
    inbetween: InbetweenConfig = dataclasses.field(default_factory=InbetweenConfig)


def resolve_config_path(name: str | os.PathLike) -> pathlib.Path:
    """A path as given, or a name under the repository's configs/ (with or without `.yaml`)."""
    p = pathlib.Path(name)
    if p.exists():
        return p
    for cand in (REPO_CONFIG_DIR / p, REPO_CONFIG_DIR / f"{p}.yaml"):
        if cand.exists():
            return cand
    raise ConfigError(f"config file '{name}' not found (looked in the working directory and "
                      f"{REPO_CONFIG_DIR})")


def split_top_level(text: str, sep: str = ",") -> list[str]:
    """Split on `sep` outside brackets and quotes (`a,[1,2],'x,y'` -> 3 parts)."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def _split_override(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise ConfigError(f"override '{item}': expected key=value (e.g. ppo.learning_rate=1e-4)")
    key, value = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override '{item}': empty key")
    return key, value


def _known_keys(node: Any, prefix: str = "") -> list[str]:
    out = []
    if isinstance(node, DictConfig):
        for k in node.keys():
            full = f"{prefix}{k}"
            out.append(full)
            child = node._get_node(k)
            if isinstance(child, DictConfig):
                out.extend(_known_keys(child, full + "."))
    return out


def _explain(e: Exception, base: DictConfig, where: str) -> ConfigError:
    key = getattr(e, "full_key", None) or ""
    msg = getattr(e, "msg", None) or str(e).splitlines()[0]
    if isinstance(e, (oc_errors.ConfigKeyError, oc_errors.ConfigAttributeError)):
        close = difflib.get_close_matches(key, _known_keys(base), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        return ConfigError(f"{where}: unknown key '{key}'{hint}")
    return ConfigError(f"{where}: key '{key}': {msg}")


def _merge(base: DictConfig, other: Any, where: str) -> DictConfig:
    try:
        return OmegaConf.merge(base, other)
    except oc_errors.OmegaConfBaseException as e:
        raise _explain(e, base, where) from None


def load_config(*files: str | os.PathLike, overrides: Sequence[str] = (),
                schema: type = Config):
    """Defaults of `schema`, then YAML `files` left to right, then dotted `overrides`.

    Returns a `schema` dataclass instance. Raises ConfigError naming the file or key for unknown
    keys, wrong types, or values a component rejects.
    """
    cfg = OmegaConf.structured(schema)
    for f in files:
        path = resolve_config_path(f)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"{path}: invalid YAML: {e}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of config sections at the top level")
        cfg = _merge(cfg, OmegaConf.create(data), str(path))
    for item in overrides:
        key, value = _split_override(item)
        if len(split_top_level(value)) > 1 and not value.strip().startswith("["):
            raise ConfigError(f"override '{item}' has several values: that is a sweep; expand it "
                              f"with expand_grid (CLI: `mjxrestore sweep`)")
        try:
            dot = OmegaConf.from_dotlist([f"{key}={value}"])
        except oc_errors.OmegaConfBaseException as e:
            raise ConfigError(f"override '{item}': {e}") from None
        cfg = _merge(cfg, dot, f"override '{item}'")
    try:
        return OmegaConf.to_object(cfg)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"config: {e}") from None
    except oc_errors.OmegaConfBaseException as e:
        raise _explain(e, cfg, "config") from None


def to_dict(cfg) -> dict:
    return OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)


def to_yaml(cfg) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def save_config(cfg, run_dir: str | os.PathLike, name: str = "config.yaml") -> pathlib.Path:
    """Write the resolved config next to a run's outputs (atomic)."""
    path = pathlib.Path(run_dir) / name
    atomic_write_text(str(path), to_yaml(cfg))
    return path


def expand_grid(overrides: Sequence[str]) -> list[list[str]]:
    """Cartesian product of comma-separated override values.

    `["a=1,2", "b=x", "c=3,4"]` -> `[["a=1","b=x","c=3"], ["a=1","b=x","c=4"], ["a=2",...], ...]`.
    List values in brackets are single values (`net.sizes=[256,256]`).
    """
    axes = []
    for item in overrides:
        key, value = _split_override(item)
        values = [value] if value.strip().startswith("[") else split_top_level(value)
        axes.append([f"{key}={v.strip()}" for v in values])
    return [list(p) for p in itertools.product(*axes)] if axes else [[]]


def load_sweep_file(path: str | os.PathLike) -> list[list[str]]:
    """Runs of a sweep file: `grid: {key: [v1, v2]}` (a product), optional `points: [[k=v, ...],
    ...]` (runs that change several keys together, e.g. a recipe's coefficients; each point is
    crossed with the grid) and `overrides: [k=v, ...]` (every run)."""
    path = pathlib.Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: cannot read sweep file: {e}") from None
    unknown = set(data) - {"grid", "points", "overrides"}
    if unknown:
        raise ConfigError(f"{path}: unknown top-level keys {sorted(unknown)} (expected grid, "
                          f"points, overrides)")
    grid = data.get("grid") or {}
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise ConfigError(f"{path}: 'grid' must map each key to a non-empty list of values")
    points = data.get("points") or [[]]
    if not isinstance(points, list) or not all(
            isinstance(p, list) and all(isinstance(o, str) and "=" in o for o in p)
            for p in points):
        raise ConfigError(f"{path}: 'points' must be a list of lists of key=value overrides "
                          f"(use [] for the base point)")
    base = list(data.get("overrides") or [])
    axes = [[f"{k}={_yaml_scalar(v)}" for v in vals] for k, vals in grid.items()]
    return [base + list(pt) + list(g) for pt in points for g in itertools.product(*axes)]


def _yaml_scalar(v) -> str:
    if isinstance(v, (list, dict)):
        return yaml.safe_dump(v, default_flow_style=True).strip()
    return str(v).lower() if isinstance(v, bool) else str(v)
