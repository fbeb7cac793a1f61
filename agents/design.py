"""Designing the actuation sequence by gradient, through the differentiable simulator.

    python -m agents.design --manifest deployer --scenario speed [--min-slots 1] [--max-slots 2]
        [--budget-s T] [--init FILE] [--starts 3] [--iterations 40] [--realisations 6]
        [--distance softdtw|euclidean|likelihood [--uncertainty K]] [--seed 0] --out runs/design

The policy PPO learns sees only the slot index, so what it learns is an open-loop sequence. This
command optimises that sequence directly, as classical optimal input design does: for each slot
count K = ``--min-slots``..``--max-slots`` and each of ``--starts`` random starts (the first from
the sequence of ``--init`` where one is given, cut or padded with empty slots), Adam raises the
objective J of ``agents.gradient_design``: the separation of the configurations' responses relative
to their spread (``--distance`` says how responses are compared), less the scenario's Eq. 11 costs,
with the thruster duties kept within ``--budget-s``. Every candidate is then scored with the exact
model and the real reward (the k-means F1 on fresh noise, ``agents.candidates.evaluate_sequence`` on
``--eval-envs`` environments), and the one of best Eq. 11 return is kept. ``--out`` gets the files
of a training run that the other commands read: ``config.json``, ``best_sequence.json`` (cut where
it identifies, as a run's), ``classifier.pt``, ``design.csv`` (one row per candidate),
``objective.png``, ``actuators.png`` and ``summary.json`` (the chosen sequence's scores, the wall
time and the command's arguments).
"""

from __future__ import annotations

import argparse
import csv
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
from agents.gradient_design import DesignProblem, optimise
from agents.run_folder import RunFolder
from vecsim.episodes.calibration import calibrate_classifier
from vecsim.episodes.core import DeployerCore
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.cli import (
    UsageError,
    bounded_int,
    interrupted,
    multiplier,
    output_dir,
    positive_float,
    positive_int,
    seed_int,
)
from vecsim.inputs.files import write_figure, write_text
from vecsim.inputs.limits import MIN_REALISATIONS
from vecsim.inputs.manifest import Manifest, ManifestError, load_manifest
from vecsim.inputs.scenario import ScenarioError, load_scenario
from vecsim.inputs.sequence import load_sequence, sequence_to_json

COLUMNS = ["slots", "start", "objective_first", "objective_last", "eval_return", "eval_f1", "eval_slots",
           "eval_thruster_on_time_s", "eval_wheel_energy_j"]  # fmt: skip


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
        manifest, scenario, args.realisations, args.seed, args.smoothing, args.distance, args.uncertainty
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
    write_figure(fig, out / "objective.png")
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
        "--uncertainty", type=multiplier, default=0.0,
        help="with --distance likelihood: the hardware deviations of the manifest's [uncertainty] times "
        "this in the objective's covariance too, so that the sequence separates the configurations "
        "whatever the hardware (default 0: the hardware as the manifest says)",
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
    except KeyboardInterrupt:
        return interrupted(args.out)
    slots = f"{summary['slots']} slot{'s' * (summary['slots'] != 1)}"
    observe = summary["slots"] - summary["best_slots_designed"]
    if observe > 0:  # the response of the designed slots goes on after them, and is watched
        slots += f" ({summary['best_slots_designed']} designed, then {observe} without actuation, to observe)"
    print(f"designed {summary['candidates']} sequences in {summary['wall_s']:.0f} s -> {args.out}")
    print(
        f"best: {slots}, return {summary['best_eval_return']:.3f} on the scoring environments, "
        f"F1 {summary['f1']:.3f} on {args.eval_envs} fresh ones, thruster on-time "
        f"{summary['thruster_on_time_s']:.1f} s, wheel energy {summary['wheel_energy_j']:.0f} J"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
