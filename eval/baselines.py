"""Is PPO worth it? Open-loop baselines with the same reward, action space and step budget.

    python -m eval.baselines [--run DIR] [--budget-steps 3200] [--population 16] [--evals 2] [--json]

Every method proposes whole sequences of ``max_slots`` actions (the observation is only the slot
index, so a policy is a sequence). A sequence is scored by the episode return it earns (paper Eq. 11,
the scenario's reward and episode rules) averaged over ``--evals`` environments with fresh noise;
every environment step spent on scoring counts against ``--budget-steps``.

* ``random search``: sequences drawn uniformly from the action box; the best is kept;
* ``cross-entropy``: a diagonal Gaussian over sequences, refitted to the best 20% of each
  population (samples clipped to the box);
* ``all thrusters full`` and ``pitch thruster full``: hand-made; the first fires every thruster at
  once (the six couples of the shipped manifests cancel), the second the thruster of most +y
  (pitch) torque;
* ``PRBS``, ``3-2-1-1`` and ``chirp``: the standard excitations of ``vecsim.excitations``, of
  ``--excitation-slots`` slots (default max_slots) within ``--excitation-budget-s`` s of thruster
  on-time (default 20), the multi-step about the pitch axis;
* ``null``: no actuation;
* ``PPO run``: the best sequence of a training run (``--run DIR``, its ``best_sequence.json``), scored
  the same way.

For each: best mean return, its F1 at the end of the episode, thruster on-time (s at full output)
and wheel electrical energy (J) per spacecraft as simulated, and the environment steps used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.evaluate import score_sequences
from eval.runs import RunError, load_run
from vecsim.action import thruster_about
from vecsim.cli import input_dir, positive_float, positive_int, seed_int
from vecsim.core import DeployerCore
from vecsim.excitations import excitation
from vecsim.manifest import ManifestError, load_manifest
from vecsim.scenario import ScenarioError, load_scenario


def run_baselines(args, manifest, scenario, ppo_sequence=None) -> list[dict]:
    """The table's rows (module docstring); ``ppo_sequence``: a run's best sequence, or None."""
    rng = np.random.default_rng(args.seed)
    probe = DeployerCore(manifest, scenario, 1, seed=args.seed)
    low, high = probe.low.numpy(), probe.high.numpy()
    slots, width = probe.max_slots, low.size
    pop = args.population
    core = DeployerCore(manifest, scenario, pop * args.evals, seed=args.seed)
    single = DeployerCore(manifest, scenario, args.evals, seed=args.seed + 7)
    rows = []
    kinds = (("PRBS", "prbs"), ("3-2-1-1", "3211"), ("chirp", "chirp"))
    count, budget = args.excitation_slots or slots, args.excitation_budget_s
    try:  # built first, so that a bad flag is refused before the searches spend their budget
        excited = {method: excitation(kind, manifest, count, budget) for method, kind in kinds}
    except ValueError as err:
        message = (
            str(err).replace("--slots", "--excitation-slots").replace("--budget-s", "--excitation-budget-s")
        )
        raise ValueError(message) from None

    def report(method, ret, detail, steps):
        rows.append({"method": method, "best_return": float(ret), **{k: float(v) for k, v in detail.items()},
                     "steps_used": int(steps)})  # fmt: skip

    # random search
    best, used = (-np.inf, None, None), 0
    while used < args.budget_steps:
        cand = rng.uniform(low, high, size=(pop, slots, width))
        ret, det, steps = score_sequences(core, cand, args.evals)
        used += steps
        k = int(np.argmax(ret))
        if ret[k] > best[0]:
            best = (ret[k], cand[k], det[k])
    report("random search", best[0], best[2], used)

    # cross-entropy method
    mean, std = (low + high) / 2 * np.ones((slots, width)), (high - low) / 2 * np.ones((slots, width))
    best, used = (-np.inf, None, None), 0
    elite = max(2, pop // 5)
    while used < args.budget_steps:
        cand = np.clip(rng.normal(mean, std, size=(pop, slots, width)), low, high)
        ret, det, steps = score_sequences(core, cand, args.evals)
        used += steps
        order = np.argsort(ret)[::-1][:elite]
        mean, std = cand[order].mean(0), cand[order].std(0) + 1e-3
        if ret[order[0]] > best[0]:
            best = (ret[order[0]], cand[order[0]], det[order[0]])
    report("cross-entropy", best[0], best[2], used)

    # hand-made sequences and the PPO run, scored on their own environments
    fixed = {}
    full = np.zeros((slots, width))
    full[:, probe.layout.thrusters] = 1.0
    fixed["all thrusters full"] = full
    pitch = np.zeros((slots, width))
    pitch[:, thruster_about(manifest, "+y")] = 1.0
    fixed["pitch thruster full"] = pitch
    for method, sequence in excited.items():
        fixed[method] = np.zeros((slots, width))
        fixed[method][: len(sequence)] = sequence.actions
    fixed["null"] = np.zeros((slots, width))
    if ppo_sequence is not None:
        seq = ppo_sequence.actions
        padded = np.zeros((slots, width))
        padded[: len(seq)] = seq
        fixed["PPO run"] = padded
    for method, sequence in fixed.items():
        single.seed(args.seed + 7)  # every fixed sequence meets the same noise
        ret, det, steps = score_sequences(single, sequence[None], args.evals)
        report(method, ret[0], det[0], steps)
    return rows


def print_table(rows: list[dict]) -> None:
    print(f"{'method':<22} {'best return':>12} {'F1':>6} {'thruster s':>11} {'wheel J':>9} {'steps':>7}")
    for r in rows:
        print(f"{r['method']:<22} {r['best_return']:>12.3f} {r['f1']:>6.3f} {r['thruster_on_time_s']:>11.1f} "
              f"{r['wheel_energy_j']:>9.0f} {r['steps_used']:>7}")  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eval.baselines", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run", type=input_dir, default=None,
        help="training output folder whose best sequence is compared (optional); its manifest and "
        "scenario are the defaults of the two flags below",
    )  # fmt: skip
    parser.add_argument("--manifest", default=None, help="manifest (default: the run's, else deployer)")
    parser.add_argument("--scenario", default=None, help="scenario (default: the run's, else speed)")
    parser.add_argument(
        "--budget-steps", type=positive_int, default=3200,
        help="environment steps per search method (default 3200)",
    )  # fmt: skip
    parser.add_argument(
        "--population", type=positive_int, default=16, help="sequences scored together (default 16)"
    )
    parser.add_argument(
        "--evals", type=positive_int, default=2, help="environments that score each sequence (default 2)"
    )
    parser.add_argument(
        "--excitation-slots", type=positive_int, default=None,
        help="slots of the standard excitations (default: the manifest's max_slots)",
    )  # fmt: skip
    parser.add_argument(
        "--excitation-budget-s", type=positive_float, default=20.0,
        help="thruster on-time of the standard excitations, s at full output over all thrusters (default 20)",
    )  # fmt: skip
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the searches and the environments")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    args = parser.parse_args(argv)
    try:
        sequence = None
        if args.run is not None:
            run = load_run(args.run, need=("config.json", "best_sequence.json"))
            for flag, given, own in (("--manifest", args.manifest, run.manifest.source),
                                     ("--scenario", args.scenario, run.scenario.source)):  # fmt: skip
                loaded = (
                    None
                    if given is None
                    else (load_manifest if flag == "--manifest" else load_scenario)(given)
                )
                if loaded is not None and Path(loaded.source).resolve() != Path(own).resolve():
                    raise RunError(f"{flag} {given}: the run {args.run} was trained with {own}")
            manifest, scenario, sequence = run.manifest, run.scenario, run.sequence
        else:
            manifest, scenario = (
                load_manifest(args.manifest or "deployer"),
                load_scenario(args.scenario or "speed"),
            )
        rows = run_baselines(args, manifest, scenario, sequence)
    except (RunError, ManifestError, ScenarioError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
