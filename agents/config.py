"""The settings of a training run, typed: PPO (paper Table 1) and the run around it.

``PPOConfig`` is the one place that holds Table 1 and the Stable-Baselines3 defaults beside it:
each field's metadata gives its help text, its source and the range it must lie in. The command's
flags and ``--help`` (``agents.train``), a scenario's ``[ppo]`` table (which overrides them), the
checkpoint and the table in ``docs/TRAINING.md`` (``ppo_table``, checked by a test) all derive
from it. ``RunConfig`` is a whole run: where, how many environments, how long, which PPO.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from dataclasses import dataclass, field, fields

from vecsim.episodes.core import DeployerCore
from vecsim.inputs.cli import integer_flag, number_flag
from vecsim.inputs.files import check_table, typed_value
from vecsim.inputs.limits import MAX_CANDIDATES, MAX_FRAMES, MAX_SPACECRAFT, MAX_THREADS
from vecsim.inputs.manifest import config_reference, load_manifest
from vecsim.inputs.scenario import ScenarioError, load_scenario


def _setting(default, help: str, source: str, check=None, flag: bool = True):
    """A PPO field: ``check`` = (text, predicate) states the valid range; ``flag``: settable by
    a command-line flag and the scenario's [ppo] table."""
    return field(default=default, metadata={"help": help, "source": source, "check": check, "flag": flag})


def _within(low: str, high: float, ok_low):
    return (f"{low} and <= {high:g}", lambda v: ok_low(v) and v <= high)


POSITIVE = ("> 0", lambda v: v > 0)
UNIT = ("in (0, 1]", lambda v: 0 < v <= 1)
AT_LEAST_ONE = (">= 1", lambda v: v >= 1)
COEFFICIENT = _within(">= 0", 100.0, lambda v: v >= 0)  # loss weights beyond 100 only overflow
RATE = _within("> 0", 1.0, lambda v: v > 0)
CLIP = _within("> 0", 10.0, lambda v: v > 0)
STEPS = _within(">= 1", 1e6, lambda v: v >= 1)
EPOCHS = _within(">= 1", 1000, lambda v: v >= 1)


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters: paper Table 1, the rest Stable-Baselines3 2.x PPO defaults."""

    n_steps: int = _setting(
        2048, "steps per environment per rollout, as SB3 counts them", "paper Table 1", STEPS
    )
    batch_size: int = _setting(64, "minibatch size", "paper Table 1", AT_LEAST_ONE)
    learning_rate: float = _setting(3e-4, "Adam learning rate", "paper Table 1", RATE)
    gamma: float = _setting(0.99, "discount factor", "paper Table 1", UNIT)
    gae_lambda: float = _setting(0.95, "GAE lambda", "paper Table 1", ("in [0, 1]", lambda v: 0 <= v <= 1))
    clip_range: float = _setting(0.2, "PPO clip range", "paper Table 1", CLIP)
    ent_coef: float = _setting(0.15, "entropy coefficient", "paper Table 1", COEFFICIENT)
    vf_coef: float = _setting(0.5, "value-loss coefficient", "paper Table 1", COEFFICIENT)
    max_grad_norm: float = _setting(0.5, "gradient-norm clip", "paper Table 1", POSITIVE)
    n_epochs: int = _setting(10, "passes over each rollout", "Stable-Baselines3 default", EPOCHS)
    hidden: tuple = _setting((64, 64), "hidden layers of the separate policy and value MLPs (tanh)",
                             "Stable-Baselines3 MlpPolicy", flag=False)  # fmt: skip
    log_std_init: float = _setting(
        0.0, "initial log-std of the Gaussian policy", "Stable-Baselines3 default", flag=False
    )
    adam_eps: float = _setting(1e-5, "Adam epsilon", "Stable-Baselines3 PPO", flag=False)
    log_std_max: float | None = _setting(
        1.5, "soft upper bound L on the policy's log-std, log sigma = L - softplus(L - theta); "
        "none: unbounded, as SB3", "ours: sigma at most e^1.5 = 4.5 (docs/RESULTS.md)",
        ("none, or > log_std_init and <= 5", lambda v: v is None or v <= 5.0),
    )  # fmt: skip


TYPES = typing.get_type_hints(PPOConfig)
DEFAULT_TOTAL_FRAMES = 20000  # environment steps of a run whose scenario gives no ppo.total_frames
FLAGS = [f for f in fields(PPOConfig) if f.metadata["flag"]]  # settable from the command line and [ppo]


def ppo_table() -> str:
    """The Markdown table of PPOConfig's fields, as docs/TRAINING.md shows it."""
    lines = ["| setting | flag | value | meaning | source |", "| --- | --- | --- | --- | --- |"]
    for f in fields(PPOConfig):
        flag = f"`--{f.name.replace('_', '-')}`" if f.metadata["flag"] else ""
        lines.append(f"| `{f.name}` | {flag} | {f.default} | {f.metadata['help']} | {f.metadata['source']} |")
    return "\n".join(lines)


def number_or_none(text: str):
    """An optional float flag's value: a number, or ``none`` (passed on as the string)."""
    if text.strip().lower() == "none":
        return "none"
    try:
        return number_flag(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be a number or none, got {text!r}") from None


def flag_type(name: str):
    """The argparse type of PPO field ``name``: ``number_flag``, ``integer_flag``, or
    ``number_or_none`` for an optional float."""
    return {float | None: number_or_none, float: number_flag, int: integer_flag}.get(TYPES[name], TYPES[name])


def _typed(name: str, value, where: str):
    kind = TYPES[name]
    if kind == float | None:
        if isinstance(value, str) and value.strip().lower() == "none":
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where} must be a number or 'none', got {value!r}")
        kind = float
    return typed_value(value, kind, where, ValueError)


def ppo_config(scenario_ppo: dict, source: str, overrides: dict) -> PPOConfig:
    """PPOConfig from the defaults, then a scenario's [ppo] table (``source`` names it in errors),
    then ``overrides`` (flag values; None = not given). Every value is checked against its range."""
    check_table(source, "ppo", scenario_ppo, {"total_frames", *(f.name for f in FLAGS)}, ScenarioError)
    values = {}
    for f in FLAGS:
        if overrides.get(f.name) is not None:
            values[f.name] = _typed(f.name, overrides[f.name], "--" + f.name.replace("_", "-"))
        elif f.name in scenario_ppo:
            values[f.name] = _typed(f.name, scenario_ppo[f.name], f"{source}: ppo.{f.name}")
    config = PPOConfig(**values)
    for f in FLAGS:
        text, ok = f.metadata["check"]
        value = getattr(config, f.name)
        if not ok(value):
            origin = "--" + f.name.replace("_", "-") if overrides.get(f.name) is not None else f"ppo.{f.name}"
            raise ValueError(f"{origin} must be {text}, got {value!r}")
    if config.log_std_max is not None and config.log_std_max <= config.log_std_init:
        origin = "--log-std-max" if overrides.get("log_std_max") is not None else "ppo.log_std_max"
        raise ValueError(
            f"{origin} must be > log_std_init ({config.log_std_init:g}), got {config.log_std_max!r}"
        )
    return config


def _run_setting(default, help: str, low: int | None = None, high: int | None = None):
    """A RunConfig field that a flag of ``agents.train`` sets: ``help`` for ``--help``; an integer
    setting lies in [``low``, ``high``] (``high`` None: unbounded)."""
    return field(default=default, metadata={"help": help, "low": low, "high": high})


@dataclass(frozen=True)
class RunConfig:
    """One training run. ``scenario`` and ``manifest`` are the files' paths as resolved;
    ``total_frames`` counts environment steps; ``labelling`` is the scenario's episode labelling,
    recorded so that a run says which one it used. The fields made by ``_run_setting`` are the
    flags of ``agents.train``, with these defaults, help and ranges (``RUN_FLAGS``)."""

    scenario: str = _run_setting("speed", "speed, fuel, fuel-long, or a scenario TOML file")
    manifest: str = _run_setting("deployer", "deployer, deployer6, or a manifest TOML file")
    num_envs: int = _run_setting(16, "batched environments", 1, MAX_SPACECRAFT)
    total_frames: int | None = _run_setting(
        None, "environment steps in all; default: the scenario's ppo.total_frames, else "
        f"{DEFAULT_TOTAL_FRAMES}", 1, MAX_FRAMES,
    )  # fmt: skip
    seed: int = _run_setting(0, "seed of the networks, the environments and the sampling")
    device: str = _run_setting("cpu", "torch device of the simulation and the networks")
    num_collectors: int = _run_setting(
        1, "collector workers: N splits --num-envs over N workers (local backend: 1 collects in this "
        "process)", 1, None,
    )  # fmt: skip
    checkpoint_every: int = _run_setting(1, "updates between checkpoints", 1)
    threads: int = _run_setting(
        1, "torch threads of each process that steps environments (use --num-collectors for more "
        "cores); other counts round some sums otherwise, so the numbers move in their last digits",
        1, MAX_THREADS,
    )  # fmt: skip
    eval_envs: int = _run_setting(
        32, "fixed environments that score the candidate sequences after every update, which "
        "chooses the best sequence", 1, MAX_SPACECRAFT,
    )  # fmt: skip
    eval_candidates: int = _run_setting(
        3, "the rollout's best whole episodes scored after every update beside the deterministic "
        "sequence, as candidates for the best sequence (with --eval-draws 0, 0 scores the "
        "deterministic sequence only, as SB3's EvalCallback)", 0, MAX_CANDIDATES,
    )  # fmt: skip
    eval_draws: int = _run_setting(
        3, "whole sequences drawn afresh from the policy after every update and scored as "
        "candidates too, from their own random stream, so the training is unchanged", 0, MAX_CANDIDATES,
    )  # fmt: skip
    ppo: PPOConfig = field(default_factory=PPOConfig)
    labelling: str = ""
    n_steps_convention: str = "per environment (SB3)"
    # the content of the manifest and scenario files (vecsim.inputs.files.content_digest), so that a resume
    # or a reader notices an edited file; empty where a config.json does not record them
    manifest_digest: str = ""
    scenario_digest: str = ""

    @property
    def frames_per_update(self) -> int:
        return self.ppo.n_steps * self.num_envs

    def to_dict(self) -> dict:
        """Plain data for config.json and the checkpoint."""
        data = dataclasses.asdict(self)
        data["ppo"] = {f.name: getattr(self.ppo, f.name) for f in FLAGS}
        return data

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        """The inverse of ``to_dict``; PPO fields it lacks take their defaults."""
        data = dict(data)
        for key in ("manifest", "scenario"):  # a run written with absolute paths reads as one with names
            if isinstance(data.get(key), str):
                data[key] = config_reference(data[key], key)
        data["ppo"] = PPOConfig(**data.get("ppo", {}))
        data.setdefault("eval_draws", 0)  # a config.json without the key scored no fresh draws
        data.setdefault("threads", 1)
        for f in RUN_FLAGS:  # a count edited by hand (1e400 reads as inf) is refused by its name
            low, high, value = f.metadata["low"], f.metadata["high"], data.get(f.name)
            if low is None or f.name not in data:
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not (value >= low and (high is None or value <= high))
            ):
                within = ("in " if high is not None else "") + run_setting_range(low, high)
                raise ValueError(f"{f.name} must be an integer {within}, got {value!r}")
        return cls(**data)


RUN_FLAGS = [f for f in fields(RunConfig) if "help" in f.metadata]  # the flags of agents.train
RUN_DEFAULTS = {f.name: f.default for f in RUN_FLAGS}


def run_setting_range(low, high) -> str:
    """A RunConfig field's range as its flag's help and errors give it: ``>= L`` or ``L..H``."""
    return f">= {low:,}" if high is None else f"{low:,}..{int(high):,}"


def check_run_setting(name: str, value) -> None:
    """ValueError naming the flag when an integer setting of RunConfig is outside its range."""
    meta = next(f for f in RUN_FLAGS if f.name == name).metadata
    low, high = meta["low"], meta["high"]
    if low is None:
        return
    if value < low or (high is not None and value > high):
        within = run_setting_range(low, high)
        raise ValueError(
            f"--{name.replace('_', '-')} must be {'' if high is None else 'in '}{within}, got {value!r}"
        )


def make_run_config(**settings) -> RunConfig:
    """A checked RunConfig: ``settings`` are RunConfig's flag fields (``RUN_FLAGS``; absent or None:
    the field's default) and PPO fields, which override the scenario's [ppo] (and total_frames) when
    not None (so ``log_std_max="none"``, the string, asks for the unbounded log-std). Bad values
    raise ValueError (or ScenarioError, ManifestError) naming the flag that sets them."""
    ppo = {f.name: settings.pop(f.name) for f in FLAGS if f.name in settings}
    unknown = settings.keys() - RUN_DEFAULTS.keys()
    if unknown:
        raise TypeError(f"make_run_config: unknown settings {sorted(unknown)}")
    run = {**RUN_DEFAULTS, **{k: v for k, v in settings.items() if v is not None}}
    scenario, manifest = load_scenario(run["scenario"]), load_manifest(run["manifest"])
    config = ppo_config(scenario.ppo, scenario.source, ppo)
    if run["total_frames"] is None:
        total_frames = scenario.ppo.get("total_frames", DEFAULT_TOTAL_FRAMES)
        if isinstance(total_frames, bool) or not isinstance(total_frames, int) or total_frames < 1:
            raise ScenarioError(
                f"{scenario.source}: ppo.total_frames must be an integer >= 1, got {total_frames!r}"
            )
        run["total_frames"] = total_frames
    for name, value in run.items():
        check_run_setting(name, value)
    num_envs, num_collectors = run["num_envs"], run["num_collectors"]
    if num_envs % num_collectors:
        raise ValueError(f"--num-envs {num_envs} must split evenly over --num-collectors {num_collectors}")
    rollout = config.n_steps * num_envs
    if config.batch_size > rollout:
        origin = "--batch-size" if ppo.get("batch_size") is not None else f"{scenario.source}: ppo.batch_size"
        raise ValueError(
            f"{origin} {config.batch_size} is larger than a rollout ({config.n_steps} steps x "
            f"{num_envs} environments = {rollout} frames)"
        )
    DeployerCore(manifest, scenario, num_envs // num_collectors)  # the manifest and scenario fit together
    return RunConfig(
        **{**run, "scenario": config_reference(scenario.source, "scenario"),
           "manifest": config_reference(manifest.source), "device": str(run["device"])},
        ppo=config, labelling=scenario.episode.labelling,
        manifest_digest=manifest.digest, scenario_digest=scenario.digest,
    )  # fmt: skip
