"""Designing the actuation sequence by gradient, through the differentiable simulator.

    python -m agents.design --manifest deployer --scenario speed [--min-slots 1] [--max-slots 2]
        [--budget-s T] [--init FILE] [--starts 3] [--iterations 40] [--realisations 6] [--seed 0]
        --out runs/design

The policy PPO learns sees only the slot index, so what it learns is an open-loop sequence. This
command optimises that sequence directly, as classical optimal input design does. For each slot
count K = ``--min-slots``..``--max-slots`` and each of ``--starts`` random starts (the first from
the sequence of ``--init`` where one is given, cut or padded with empty slots), the actions (K, A)
are kept within their bounds by ``a = low + (high - low) sigmoid(u)`` (with ``--budget-s``, the thruster
duties then scaled down together where they would fire more than T s at full output over the
sequence, summed over all thrusters: ``within_budget``) and ``u`` is raised by Adam on

    J = smooth-min over configuration pairs (i, j) of log( D(m_i, m_j) / (s_i + s_j) )
        - sum over slots of (a1 C_GT + a2 C_RW)

with the responses of every configuration to the sequence simulated for ``--realisations`` noisy
spacecraft each (the same draws at every iteration) and preprocessed as the classifier sees them
(``vecsim.identification.preprocessing``): ``m_i`` the mean response of configuration i, ``s_i`` the
mean soft-DTW divergence of its realisations from ``m_i``, ``D`` the soft-DTW divergence
(``vecsim.softdtw.metric``, exact gradients), the cost terms those of the scenario's Eq. 11. With
``--distance euclidean``, ``D`` and ``s_i`` use the time-aligned squared distance instead: the
separation, relative to the spread, that a likelihood on the gyro rates weighs (``eval.identify
--method likelihood``), where soft-DTW forgives shifts in time. With ``--distance likelihood``, the
ratio of pair (i, j) is the chi-square distance that the multiple-model likelihood
(``vecsim.identification.likelihood``) sees between them: the mean of ``(n_i - n_j)^T C_j^-1 (n_i -
n_j)`` and its mirror, ``n_i`` the noise-free response of configuration i and ``C_j = sigma^2 I +
D_j D_j^T`` the covariance of j's measured response, from the gyro noise and each actuator error
source at its manifest 1-sigma (first order), so that a difference the thruster errors could also
make counts for little.

Switches: the thrusters' minimum on-time is a jump, so the gradient is taken through its smooth
surrogate (``vecsim.physics.actuators.pwm_on_time`` with ``smoothing``: a duty below the threshold is led
up to it); the PWM edges make the torque piecewise linear in the duty, and autograd takes their
one-sided slopes. Every candidate is then scored with the exact model and the real reward (the
k-means F1 on fresh noise, ``agents.candidates.evaluate_sequence`` on ``--eval-envs`` environments), and
the one of best Eq. 11 return is kept. ``--out`` gets the files of a training run that the other
commands read: ``config.json``, ``best_sequence.json`` (cut where it identifies, as a run's),
``classifier.pt``, ``design.csv`` (one row per candidate), ``objective.png``, ``actuators.png``
and ``summary.json`` (the chosen sequence's scores, the wall time and the command's arguments).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents.candidates import evaluate_sequence, identifying_sequence
from agents.config import make_run_config
from agents.figures import plot_actuators, pyplot
from agents.run_folder import RunFolder
from vecsim.episodes.calibration import calibrate_classifier
from vecsim.episodes.core import DeployerCore
from vecsim.episodes.reward import cost_normalisers
from vecsim.identification.likelihood import residual_model, simulated_responses, whitened
from vecsim.identification.preprocessing import classifier_series
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.cli import UsageError, bounded_int, output_dir, positive_float, positive_int, seed_int
from vecsim.inputs.files import replacing, write_text
from vecsim.inputs.limits import MIN_REALISATIONS
from vecsim.inputs.manifest import Manifest, ManifestError, load_manifest
from vecsim.inputs.scenario import Scenario, ScenarioError, candidate_stages, load_scenario
from vecsim.inputs.sequence import load_sequence, sequence_to_json
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.noise import draw_realisation, measure_rates
from vecsim.physics.rollout import gyro_period_steps, run_sequence
from vecsim.softdtw.metric import cdist_soft_dtw_normalized

COLUMNS = ["slots", "start", "objective_first", "objective_last", "eval_return", "eval_f1", "eval_slots",
           "eval_thruster_on_time_s", "eval_wheel_energy_j"]  # fmt: skip


@dataclasses.dataclass(frozen=True)
class DesignProblem:
    """Everything the objective needs that does not change while the actions do: a plant of
    (C, R) spacecraft (C configurations, R noisy realisations each), the gyro noise draws, the
    preprocessing and the scenario's cost weights."""

    manifest: Manifest
    scenario: Scenario
    plant: Plant
    realisations: int
    noise_seed: int
    smoothing: float
    configurations: tuple = ()  # the C candidate configurations (``Manifest.configuration``)
    # between responses: "softdtw", "euclidean" (time-aligned, squared) or "likelihood" (chi-square)
    distance: str = "softdtw"

    @classmethod
    def build(
        cls, manifest: Manifest, scenario: Scenario, realisations: int, seed: int, smoothing: float,
        distance: str = "softdtw",
    ):  # fmt: skip
        stages = list(candidate_stages(scenario, manifest))
        configs = [manifest.configuration(s) for s in stages]
        shape = (len(configs), realisations)
        realisation = draw_realisation(manifest, shape, torch.Generator().manual_seed(seed))
        plant = dataclasses.replace(
            Plant.of_configurations(manifest, configs, realisation, shape, axis=0), min_on_smoothing=smoothing
        )
        return cls(manifest, scenario, plant, realisations, seed + 1, smoothing, tuple(configs), distance)

    def responses(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Classifier series (C, R, T, 3) of ``actions`` (K, A), and the usage: thruster on-time
        (C, R, N) s and wheel energy (C, R, M) J."""
        slots = actions.shape[0]
        durations = [self.manifest.simulation.slot_duration] * slots
        state = initial_state(self.plant, self.plant.realisation.omega0)
        every = gyro_period_steps(self.manifest)
        _, _, samples, usage = run_sequence(self.plant, state, actions, durations, every)
        rates = measure_rates(samples.omega, self.plant.realisation.gyro_bias, self.manifest.gyro.noise_sigma,
                              torch.Generator().manual_seed(self.noise_seed))  # fmt: skip
        clf = self.scenario.classifier
        per_mean = round(self.manifest.gyro.rate_hz / clf.sample_hz)
        series = classifier_series(rates, per_mean, clf.rate_scale)
        return series, usage.thruster_on_time, usage.wheel_energy

    def likelihood_distances(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The symmetrised chi-square distances (C, C) between the configurations' noise-free
        responses to ``actions`` (K, A) (module docstring), and their usage: thruster on-time (C, N)
        s and wheel energy (C, M) J."""
        durations = [self.manifest.simulation.slot_duration] * actions.shape[0]
        responses, usage = simulated_responses(
            self.manifest, actions, durations, self.configurations, torch.zeros(1, 3), self.smoothing
        )
        nominal, D, noise = residual_model(self.manifest, responses[0])  # (C, L), (C, L, P)
        quad, _ = whitened(nominal[:, None] - nominal[None], D[None], noise)  # (C, C): i under j's model
        return (quad + quad.T) / 2, usage.thruster_on_time[0, :, 0], usage.wheel_energy[0, :, 0]

    def objective(self, actions: torch.Tensor, temperature: float = 0.3) -> torch.Tensor:
        """J (module docstring) of ``actions`` (K, A), a 0-dim tensor."""
        C = len(self.configurations)
        i, j = torch.triu_indices(C, C, 1)
        if self.distance == "likelihood":
            between, on_time, energy = self.likelihood_distances(actions)
            ratio = between[i, j].clamp_min(1e-12)
        else:
            series, on_time, energy = self.responses(actions)
            means = series.mean(1)  # (C, T, 3)
            if self.distance == "euclidean":  # what a likelihood on the time-aligned rates weighs
                between = ((means[:, None] - means[None]) ** 2).sum((-2, -1))  # (C, C)
                spread = ((series - means[:, None]) ** 2).sum((-2, -1)).mean(-1)  # (C,)
            else:
                gamma = self.scenario.classifier.gamma
                between = cdist_soft_dtw_normalized(means, None, gamma)  # (C, C)
                spread = cdist_soft_dtw_normalized(series, means[:, None], gamma)[..., 0].mean(-1)  # (C,)
            ratio = between[i, j].clamp_min(1e-12) / (spread[i] + spread[j]).clamp_min(1e-12)
        separation = -temperature * torch.logsumexp(-torch.log(ratio) / temperature, 0)
        rew = self.scenario.reward
        thruster_s, wheel_j = cost_normalisers(self.manifest)  # Eq. 11's, as the environment's
        thruster_cost = on_time.sum(-1).mean() / thruster_s
        wheel_cost = energy.abs().sum(-1).mean() / wheel_j
        return separation - rew.a1 * thruster_cost - rew.a2 * wheel_cost


def bounded(u: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Actions within [low, high] of unconstrained ``u``: low + (high - low) sigmoid(u)."""
    return low + (high - low) * torch.sigmoid(u)


def within_budget(actions: torch.Tensor, manifest: Manifest, budget_s: float | None) -> torch.Tensor:
    """``actions`` (K, A) with the thruster duties scaled down by one factor where, at full output
    over their slots, they would fire more than ``budget_s`` s summed over all thrusters (None: no
    budget). The minimum on-time only shortens firings, so the sequence spends at most the budget."""
    if budget_s is None:
        return actions
    thrusters = ActionLayout.of(manifest).thrusters
    spent = actions[:, thrusters].sum() * manifest.simulation.slot_duration
    scale = torch.clamp(budget_s / spent.clamp_min(1e-12), max=1.0)
    scaled = actions.clone()
    scaled[:, thrusters] = actions[:, thrusters] * scale
    return scaled


def unbounded(
    actions: torch.Tensor, low: torch.Tensor, high: torch.Tensor, margin: float = 1e-3
) -> torch.Tensor:
    """The ``u`` of ``bounded`` for ``actions`` (K, A), kept ``margin`` of the range inside the bounds
    (at a bound the sigmoid's slope is zero): an --init thruster that is off starts at duty 0.001."""
    return torch.logit(((actions - low) / (high - low)).clamp(margin, 1 - margin))


def optimise(
    problem: DesignProblem, slots: int, iterations: int, lr: float, generator, bar=None, budget_s=None,
    start: torch.Tensor | None = None,
):  # fmt: skip
    """Adam on J from a random start, or from the actions ``start`` (K, A); returns (actions (K, A),
    J at the start, J at the end)."""
    low, high = ActionLayout.of(problem.manifest).bounds()
    u = torch.randn(slots, low.numel(), generator=generator, dtype=torch.float64)  # drawn either way:
    if start is not None:  # the other starts are those of a run without --init
        u = unbounded(start, low, high)
    u = u.requires_grad_()
    optimiser = torch.optim.Adam([u], lr=lr)
    first = last = None
    feasible = lambda u: within_budget(bounded(u, low, high), problem.manifest, budget_s)  # noqa: E731
    for _ in range(iterations):
        optimiser.zero_grad()
        value = problem.objective(feasible(u))
        (-value).backward()
        optimiser.step()
        last = value.item()
        first = last if first is None else first
        if bar is not None:
            bar.update(1)
            bar.set_postfix(J=f"{last:.3f}")
    with torch.no_grad():
        actions = feasible(u)
        last = float(problem.objective(actions))
    return actions.detach(), first, last


def design(args, folder: RunFolder) -> dict:
    """The design the flags ``args`` ask for (module docstring), written into ``folder``."""
    manifest, scenario = load_manifest(args.manifest), load_scenario(args.scenario)
    max_slots = args.max_slots or manifest.simulation.max_slots
    if max_slots > manifest.simulation.max_slots:
        raise UsageError(
            f"--max-slots {max_slots} is more than the manifest's max_slots {manifest.simulation.max_slots}"
        )
    if args.min_slots > max_slots:
        raise UsageError(f"--min-slots {args.min_slots} is more than --max-slots {max_slots}")
    init = None if args.init is None else initial_actions(args.init, manifest)
    torch.manual_seed(args.seed)
    problem = DesignProblem.build(
        manifest, scenario, args.realisations, args.seed, args.smoothing, args.distance
    )
    generator = torch.Generator().manual_seed(args.seed)
    candidates, rows = [], []
    start_time = time.perf_counter()
    total = (max_slots - args.min_slots + 1) * args.starts * args.iterations
    width = ActionLayout.of(manifest).size
    with tqdm(total=total, unit="step", disable=args.no_progress, desc="design") as bar:
        scorer = DeployerCore(manifest, scenario, args.eval_envs, seed=args.seed + 1)
        best = -np.inf
        for slots in range(args.min_slots, max_slots + 1):
            for start in range(args.starts):
                begin = None  # a random start; the first from --init, cut or padded with empty slots
                if init is not None and start == 0:
                    begin = torch.zeros(slots, width, dtype=torch.float64)
                    begin[: len(init)] = init[:slots]
                actions, first, last = optimise(
                    problem, slots, args.iterations, args.lr, generator, bar, args.budget_s, begin
                )
                padded = torch.zeros(manifest.simulation.max_slots, width, dtype=torch.float64)
                padded[:slots] = actions
                score = evaluate_sequence(padded, scorer, args.seed + 1)  # every candidate: the same noise
                best = max(best, score["eval_return"])
                bar.set_postfix(J=f"{last:.3f}", best_return=f"{best:.3f}")
                candidates.append(padded)
                rows.append({"slots": slots, "start": start, "objective_first": first, "objective_last": last,
                             **score})  # fmt: skip
    wall = time.perf_counter() - start_time
    pick = max(range(len(rows)), key=lambda k: (rows[k]["eval_return"], -k))  # the first, on a tie
    fresh = DeployerCore(manifest, scenario, args.eval_envs, seed=args.seed + 2)
    sequence, score = identifying_sequence(candidates[pick], fresh)
    classifier = calibrate_classifier(
        manifest, scenario, sequence, realisations=scenario.classifier.realisations
    )
    summary = {"candidates": len(rows), "best": pick, "best_slots_designed": rows[pick]["slots"],
               "best_eval_return": rows[pick]["eval_return"], "slots": len(sequence), **score,
               "held_out_accuracy": classifier.calibration["held_out_accuracy"], "budget_s": args.budget_s,
               "wall_s": wall, "arguments": arguments(args)}  # fmt: skip
    with folder:  # a run that --overwrite replaces stays until every new file is written
        write_outputs(args, manifest, scenario, sequence, classifier, rows)
        write_text(args.out / "summary.json", json.dumps(summary, indent=2))
    return summary


def arguments(args) -> dict:
    """The command's flags as ``summary.json`` records them, so that a design can be repeated."""
    skip = ("no_progress", "overwrite")
    return {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items() if k not in skip}


def initial_actions(path, manifest: Manifest) -> torch.Tensor:
    """The actions (S, A) of the sequence file ``path`` (``--init``), whose slots must last the
    manifest's slot each, as the designed ones do."""
    sequence = load_sequence(path, manifest)
    slot = manifest.simulation.slot_duration
    for k, duration in enumerate(sequence.durations):
        if abs(duration - slot) > 1e-9 * slot:
            raise UsageError(
                f"--init {path}: slot {k} lasts {duration:g} s; the designed slots last {slot:g} s"
            )
    return torch.as_tensor(sequence.actions, dtype=torch.float64)


def write_outputs(args, manifest, scenario, sequence, classifier, rows) -> None:
    """config.json, best_sequence.json, classifier.pt, design.csv and the two figures."""
    out = args.out
    config = make_run_config(
        scenario=scenario.source, manifest=manifest.source, seed=args.seed, eval_envs=args.eval_envs
    )
    write_text(out / "config.json", json.dumps(config.to_dict(), indent=2, sort_keys=True))
    write_text(out / "best_sequence.json", json.dumps(sequence_to_json(sequence, manifest), indent=2))
    classifier.save(out / "classifier.pt")
    with open(out / "design.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    title = f"{out.name} ({scenario.name}, {manifest.name})"
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for slots in sorted({r["slots"] for r in rows}):
        mine = [r for r in rows if r["slots"] == slots]
        ax.plot(
            [r["objective_last"] for r in mine], [r["eval_return"] for r in mine], "o", label=f"{slots} slots"
        )
    ax.set_xlabel("objective J after the optimisation")
    ax.set_ylabel("Eq. 11 return on the scoring environments")
    ax.set_title(f"Designed sequences: {title}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with replacing(out / "objective.png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    plot_actuators(sequence, ActionLayout.of(manifest), out / "actuators.png", title)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m agents.design", description=__doc__.split("\n\n")[0])
    parser.add_argument("--manifest", default="deployer", help="manifest name or file (default deployer)")
    parser.add_argument(
        "--scenario", default="speed", help="scenario: reward weights and classifier (default speed)"
    )
    parser.add_argument(
        "--min-slots", type=positive_int, default=1, help="the fewest slots designed (default 1)"
    )
    parser.add_argument(
        "--max-slots",
        type=positive_int,
        default=2,
        help="design sequences of --min-slots..K slots (default 2)",
    )
    parser.add_argument(
        "--budget-s", type=positive_float, default=None,
        help="propellant budget: s of thruster on-time at full output over the sequence, summed over all "
        "thrusters (default: none; the scenario's a1 still charges every second)",
    )  # fmt: skip
    parser.add_argument(
        "--starts",
        type=positive_int,
        default=3,
        help="starts per slot count, random but for --init's (default 3)",
    )
    parser.add_argument(
        "--init", default=None,
        help="sequence JSON the first start of every slot count begins from (cut to the slot count, or "
        "padded with empty slots; default: every start random)",
    )  # fmt: skip
    parser.add_argument(
        "--iterations", type=positive_int, default=40, help="Adam steps per start (default 40)"
    )
    parser.add_argument("--lr", type=positive_float, default=0.2, help="Adam step size on u (default 0.2)")
    parser.add_argument(
        "--realisations", type=bounded_int(10_000, MIN_REALISATIONS), default=6,
        help=f"noisy spacecraft per configuration in the objective, {MIN_REALISATIONS}..10000 (default 6)",
    )  # fmt: skip
    parser.add_argument(
        "--distance", choices=("softdtw", "euclidean", "likelihood"), default="softdtw",
        help="distance between responses in the objective: the soft-DTW divergence the classifier "
        "uses (default), the time-aligned squared distance over the noisy realisations' spread, or "
        "the chi-square distance of the multiple-model likelihood (noise-free responses, the "
        "actuator errors and gyro noise in the covariance; --realisations then unused)",
    )  # fmt: skip
    parser.add_argument(
        "--smoothing", type=positive_float, default=0.005,
        help="s; width of the smooth surrogate of the minimum on-time in the gradient (default 0.005)",
    )  # fmt: skip
    parser.add_argument(
        "--eval-envs", type=positive_int, default=32,
        help="environments that score each candidate, and as many others that score the chosen one "
        "(default 32)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the starts and the noise (default 0)"
    )
    parser.add_argument(
        "--out", type=output_dir, required=True,
        help="output folder (module docstring); one that holds files needs --overwrite",
    )  # fmt: skip
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace the run in OUT (any kind): its files stay until the new ones are all written",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        folder = RunFolder(args.out, overwrite=args.overwrite)
        folder.check()  # before the work: a folder that holds another run needs --overwrite
        summary = design(args, folder)
    except (ManifestError, ScenarioError, UsageError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    slots = f"{summary['slots']} slot{'s' * (summary['slots'] != 1)}"
    print(f"designed {summary['candidates']} sequences in {summary['wall_s']:.0f} s -> {args.out}")
    print(
        f"best: {slots}, return {summary['best_eval_return']:.3f} on the scoring environments, "
        f"F1 {summary['f1']:.3f} on {args.eval_envs} fresh ones, thruster on-time "
        f"{summary['thruster_on_time_s']:.1f} s, wheel energy {summary['wheel_energy_j']:.0f} J"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
