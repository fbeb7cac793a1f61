"""Scenarios: reward weights, episode rules, classifier settings and PPO settings (TOML).

Shipped under ``configs/scenarios/``: ``speed``, ``fuel`` and ``fuel-long`` (paper 3.2-3.4). Every key
is checked: an unknown scenario, section or key, a missing key or a value of the wrong type is a
``ScenarioError`` naming it. The keys, their units and defaults are in ``docs/MODEL.md``. The
``[ppo]`` table (overrides of Table 1 and the run length ``total_frames``) is kept as read here and
checked by the trainer, which owns those settings (``agents.config``).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from importlib import resources
from pathlib import Path

from vecsim.inputs.files import check_table, content_digest, read_toml, typed_value
from vecsim.inputs.limits import MAX_GAMMA, MIN_GAMMA, MIN_REALISATIONS, RATE_SCALE_RANGE, REWARD_WEIGHT_RANGE


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the scenario and the key."""


@dataclass(frozen=True)
class Reward:
    """Weights of paper Eq. 11, ``r = -a0 C_t - a1 C_GT - a2 C_RW + a3 F1``, and the penalty paid
    once on a step that exceeds the rate limit."""

    a0: float
    a1: float
    a2: float
    a3: float
    rate_limit_penalty: float = 0.0


@dataclass(frozen=True)
class Episode:
    """``labelling``: "horizon" (success, the rate limit and the slot limit all terminate: the
    observation is the slot count, so the slot limit is part of the state and reaching it ends the
    episode; only a rollout's end bootstraps), "gym" (success and the rate limit terminate, the slot
    limit truncates) or "paper" (the rate limit and the slot limit terminate, F1 = 1 truncates,
    paper 3.1).
    ``stages``: the candidate configurations (indices into the manifest's), all when empty."""

    labelling: str = "horizon"
    stages: tuple = ()


@dataclass(frozen=True)
class Classifier:
    """Soft-DTW k-means on the response so far: ``gamma``; ``mode`` "exact" (from scratch every
    step) or "incremental" (warm-started from the last step, ``vecsim.episodes.labellers``); ``dtype`` of
    its soft-DTW evaluations, "float64" or "float32"; rates
    averaged over each period of ``sample_hz`` and multiplied by ``rate_scale``; ``realisations``
    noisy spacecraft per configuration; k-means ``max_iter``, ``n_init``, ``max_iter_barycenter``."""

    gamma: float = 1.0
    mode: str = "incremental"
    dtype: str = "float32"
    sample_hz: float = 1.0
    rate_scale: float = 1000.0
    realisations: int = 10
    max_iter: int = 10
    n_init: int = 1
    max_iter_barycenter: int = 100


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    reward: Reward
    episode: Episode
    classifier: Classifier
    ppo: dict  # the [ppo] table as read: key -> number (agents.config checks it)
    digest: str = ""  # of the tables it was parsed from (vecsim.inputs.files.content_digest)


SECTIONS = {"reward": Reward, "episode": Episode, "classifier": Classifier}
LABELLINGS = ("horizon", "gym", "paper")
MODES = ("exact", "incremental")
DTYPES = ("float64", "float32")  # the precision of the reward's soft-DTW


_KINDS = {"float": float, "int": int, "str": str, "tuple": tuple}


def _typed(source: str, key: str, value, kind: type):
    """Check ``value`` against the field's type (float, int, str, tuple of ints)."""
    if kind is tuple:
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise ScenarioError(f"{source}: {key} must be a list of integers, got {value!r}")
        return tuple(value)
    return typed_value(value, kind, f"{source}: {key}", ScenarioError)


def _section(source: str, name: str, table, cls):
    known = {f.name: f for f in fields(cls)}
    check_table(source, name, table, known, ScenarioError)
    values = {}
    for key, field in known.items():
        if key in table:
            values[key] = _typed(source, f"{name}.{key}", table[key], _KINDS[field.type])
        elif field.default is MISSING:  # no default: required (the reward weights)
            raise ScenarioError(f"{source}: missing required key {name}.{key}")
    return cls(**values)


def _ppo_table(source: str, table) -> dict:
    if not isinstance(table, dict):
        raise ScenarioError(f"{source}: [ppo] must be a table, got {table!r}")
    for key, value in table.items():  # "none": an optional setting left unset (ppo.log_std_max)
        none = isinstance(value, str) and value.strip().lower() == "none"
        if not none and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ScenarioError(f"{source}: ppo.{key} must be a number or 'none', got {value!r}")
    return dict(table)


def _check_reward(source: str, reward: Reward) -> None:
    """Eq. 11's weights: each 0 or within REWARD_WEIGHT_RANGE (never negative: a negative cost pays
    for slots, propellant or energy), and a3 > 0, else identifying earns nothing."""
    low, high = REWARD_WEIGHT_RANGE
    for key in ("a0", "a1", "a2", "a3", "rate_limit_penalty"):
        value = getattr(reward, key)
        if value != 0.0 and not low <= value <= high:
            raise ScenarioError(f"{source}: reward.{key} must be 0 or in [{low:g}, {high:g}], got {value!r}")
    if reward.a3 == 0.0:
        raise ScenarioError(f"{source}: reward.a3 must be > 0: with a3 = 0 identifying earns no reward")


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    check_table(source, "", data, {"name", "description", "ppo", *SECTIONS}, ScenarioError)
    if "reward" not in data:
        raise ScenarioError(f"{source}: missing required section [reward]")
    parts = {name: _section(source, name, data.get(name, {}), cls) for name, cls in SECTIONS.items()}
    if parts["episode"].labelling not in LABELLINGS:
        raise ScenarioError(
            f"{source}: episode.labelling must be one of {LABELLINGS}, got {parts['episode'].labelling!r}"
        )
    c = parts["classifier"]
    if c.mode not in MODES:
        raise ScenarioError(f"{source}: classifier.mode must be one of {MODES}, got {c.mode!r}")
    if c.dtype not in DTYPES:
        raise ScenarioError(f"{source}: classifier.dtype must be one of {DTYPES}, got {c.dtype!r}")
    for key in ("gamma", "sample_hz", "rate_scale"):
        if not getattr(c, key) > 0:
            raise ScenarioError(f"{source}: classifier.{key} must be > 0, got {getattr(c, key)!r}")
    for key, low, high in (
        # one response per configuration has no spread for the open-set threshold, and k-means of
        # one per configuration gives F1 = 1 whatever the sequence
        ("realisations", MIN_REALISATIONS, 10_000),
        ("max_iter", 1, 10_000),
        ("n_init", 1, 100),
        ("max_iter_barycenter", 1, 10_000),
    ):
        if not low <= getattr(c, key) <= high:
            raise ScenarioError(
                f"{source}: classifier.{key} must be in {low}..{high}, got {getattr(c, key)!r}"
            )
    for key, (low, high) in (("gamma", (MIN_GAMMA, MAX_GAMMA)), ("rate_scale", RATE_SCALE_RANGE)):
        if not low <= getattr(c, key) <= high:
            raise ScenarioError(
                f"{source}: classifier.{key} must be in [{low:g}, {high:g}], got {getattr(c, key)!r}"
            )
    _check_reward(source, parts["reward"])
    return Scenario(
        name=str(data.get("name", Path(source).stem)),
        description=str(data.get("description", "")),
        source=source,
        ppo=_ppo_table(source, data.get("ppo", {})),
        digest=content_digest(data),
        **parts,
    )


def candidate_stages(scenario: Scenario, manifest) -> tuple:
    """The stages (indices into the manifest's configurations) an episode identifies among: the
    scenario's ``episode.stages``, or every configuration of the manifest."""
    return tuple(scenario.episode.stages) or tuple(range(len(manifest.configurations)))


def scenario_names() -> list[str]:
    shipped = resources.files("vecsim.configs").joinpath("scenarios")
    return sorted(p.name.removesuffix(".toml") for p in shipped.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """A scenario by shipped name (``speed``, ``fuel``, ``fuel-long``) or from a TOML file; a
    ``Scenario`` is returned as it is."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = Path(name_or_path)
    if not path.is_file():  # a shipped name, also where a folder of that name lies here
        entry = resources.files("vecsim.configs").joinpath("scenarios", f"{name_or_path}.toml")
        if entry.is_file():
            path = Path(str(entry))
        elif not path.exists():
            raise ScenarioError(
                f"unknown scenario {str(name_or_path)!r}: not a file, and the shipped scenarios are "
                f"{scenario_names()}"
            )
    return parse_scenario(read_toml(path, "scenario", ScenarioError), source=str(path))
