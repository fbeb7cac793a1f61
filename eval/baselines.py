"""Is PPO worth it? Open-loop baselines with the same reward, action space and step budget.

    python -m eval.baselines [--run DIR] [--budget-steps 3200] [--population 16] [--evals 2]
                             [--score-envs 32] [--json]

Every method proposes whole sequences of ``max_slots`` actions (the observation is only the slot
index, so a policy is a sequence). A sequence is scored by the episode return it earns (paper Eq. 11,
the scenario's reward and episode rules). The searches score their candidates on ``--evals``
environments with fresh noise each, and every environment step spent so counts against
``--budget-steps``; their best, by that score, is their sequence.

* ``random search``: sequences drawn uniformly from the action box; the best is kept;
* ``cross-entropy``: a diagonal Gaussian over sequences, refitted to the best 20% of each
  population (samples clipped to the box);
* ``all thrusters full`` and ``pitch thruster full``: hand-made; the first fires every thruster at
  once (the six couples of the shipped manifests cancel), the second the thruster of most +y
  (pitch) torque;
* ``PRBS``, ``3-2-1-1`` and ``chirp``: the standard excitations of ``vecsim.identification.excitations``, of
  ``--excitation-slots`` slots (default max_slots) within ``--excitation-budget-s`` s of thruster
  on-time (default 20), the multi-step about the pitch axis;
* ``null``: no actuation;
* ``run DIR``: the best sequence of a training or design run (``--run DIR``, its
  ``best_sequence.json``; ``--run`` may be given several times, for runs of the same manifest and
  scenario).

Every method's sequence is then scored on the same ``--score-envs`` fresh environments (seed + 7,
re-seeded for each, so that every sequence meets the same noise). For each: the search's own
score of its best (searches only; the best of many noisy scores, which flatters it), the mean
return on the scoring environments with its 95% interval (1.96 standard errors), the F1 at the end
of the episode, the slots the episodes took, thruster on-time (s at full output) and wheel
electrical energy (J) per spacecraft as simulated, and the environment steps the search used.

``--paired``: every method against the first ``--run`` on those same environments (common random
numbers): the mean of the per-environment differences in return (the method's less the run's) with
its 95% interval (Student's t) and the two-sided p-value of the paired t-test, and the p-value of
the exact sign test on the environments where the two differ. A difference whose interval holds 0
is not shown, however the means compare.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from agents.candidates import score_sequences
from agents.run_folder import RunError, load_run
from vecsim.episodes.core import DeployerCore
from vecsim.identification.excitations import excitation
from vecsim.inputs.action import thruster_about
from vecsim.inputs.cli import input_dir, positive_float, positive_int, seed_int
from vecsim.inputs.manifest import ManifestError, load_manifest
from vecsim.inputs.scenario import ScenarioError, load_scenario


def run_baselines(args, manifest, scenario, runs: dict | None = None) -> list[dict]:
    """The table's rows (module docstring); ``runs``: the runs' best sequences by folder name."""
    rng = np.random.default_rng(args.seed)
    probe = DeployerCore(manifest, scenario, 1, seed=args.seed)
    low, high = probe.low.numpy(), probe.high.numpy()
    slots, width = probe.max_slots, low.size
    pop = args.population
    core = DeployerCore(manifest, scenario, pop * args.evals, seed=args.seed)
    kinds = (("PRBS", "prbs"), ("3-2-1-1", "3211"), ("chirp", "chirp"))
    count, budget = args.excitation_slots or slots, args.excitation_budget_s
    try:  # built first, so that a bad flag is refused before the searches spend their budget
        excited = {method: excitation(kind, manifest, count, budget) for method, kind in kinds}
    except ValueError as err:
        message = (
            str(err).replace("--slots", "--excitation-slots").replace("--budget-s", "--excitation-budget-s")
        )
        raise ValueError(message) from None

    # the searches: each reports its best sequence and the score it gave itself
    searched = {}
    best, used = (-np.inf, None), 0
    while used < args.budget_steps:  # random search
        cand = rng.uniform(low, high, size=(pop, slots, width))
        ret, _, steps = score_sequences(core, cand, args.evals)
        used += steps
        k = int(np.argmax(ret))
        if ret[k] > best[0]:
            best = (ret[k], cand[k])
    searched["random search"] = (*best, used)

    mean, std = (low + high) / 2 * np.ones((slots, width)), (high - low) / 2 * np.ones((slots, width))
    best, used = (-np.inf, None), 0
    elite = max(2, pop // 5)
    while used < args.budget_steps:  # cross-entropy method
        cand = np.clip(rng.normal(mean, std, size=(pop, slots, width)), low, high)
        ret, _, steps = score_sequences(core, cand, args.evals)
        used += steps
        order = np.argsort(ret)[::-1][:elite]
        mean, std = cand[order].mean(0), cand[order].std(0) + 1e-3
        if ret[order[0]] > best[0]:
            best = (ret[order[0]], cand[order[0]])
    searched["cross-entropy"] = (*best, used)

    # hand-made sequences, standard excitations and the runs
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
    for name, sequence in (runs or {}).items():
        fixed[f"run {name}"] = np.zeros((slots, width))
        fixed[f"run {name}"][: len(sequence)] = sequence.actions

    # every method's sequence on the same fresh scoring environments
    rows = []
    scoring = DeployerCore(manifest, scenario, args.score_envs, seed=args.seed + 7)
    every = {m: (own, seq, used) for m, (own, seq, used) in searched.items()}
    every.update({m: (None, seq, 0) for m, seq in fixed.items()})
    per_env = {}
    for method, (own, sequence, used) in every.items():
        scoring.seed(args.seed + 7)  # every sequence meets the same noise
        ret, det, steps = score_sequences(scoring, sequence[None], args.score_envs, keep_returns=True)
        detail = det[0]
        per_env[method] = detail["returns"]
        rows.append({
            "method": method, "search_return": None if own is None else float(own), "return": float(ret[0]),
            "return_ci95": 1.96 * float(detail["return_sd"]) / np.sqrt(args.score_envs),
            "f1": float(detail["f1"]), "thruster_on_time_s": float(detail["thruster_on_time_s"]),
            "wheel_energy_j": float(detail["wheel_energy_j"]), "slots": steps / args.score_envs,
            "search_steps": int(used),
        })  # fmt: skip
    if args.paired:
        reference = f"run {next(iter(runs))}"
        for row in rows:
            row.update(paired(per_env[row["method"]], per_env[reference]))
    return rows


def paired(returns: np.ndarray, reference: np.ndarray) -> dict:
    """The paired comparison of per-environment returns (E,) with the reference's (E,) on the
    same environments (module docstring)."""
    diff = returns - reference
    n, mean = len(diff), float(diff.mean())
    if n < 2 or not diff.any():
        return {"diff": mean, "diff_ci95": 0.0, "p_ttest": 1.0, "p_sign": 1.0}
    half = float(stats.t.ppf(0.975, n - 1) * diff.std(ddof=1) / np.sqrt(n))
    p_ttest = float(stats.ttest_rel(returns, reference).pvalue) if diff.std() > 0 else 0.0
    differ = diff[diff != 0]
    p_sign = float(stats.binomtest(int((differ > 0).sum()), len(differ)).pvalue)
    return {"diff": mean, "diff_ci95": half, "p_ttest": p_ttest, "p_sign": p_sign}


def print_table(rows: list[dict]) -> None:
    width = max(20, *(len(r["method"]) for r in rows))  # run names can be long
    print(f"{'method':<{width}} {'search':>8} {'return':>16} {'F1':>6} {'slots':>6} {'thruster s':>11} "
          f"{'wheel J':>8} {'steps':>6}", end="")  # fmt: skip
    print(f" {'minus the first run':>19} {'p t-test':>8} {'p sign':>8}" if "diff" in rows[0] else "")
    for r in rows:
        own = "" if r["search_return"] is None else f"{r['search_return']:.3f}"
        score = f"{r['return']:.3f} +- {r['return_ci95']:.3f}"
        cost = f"{r['thruster_on_time_s']:>11.1f} {r['wheel_energy_j']:>8.0f}"
        print(f"{r['method']:<{width}} {own:>8} {score:>16} {r['f1']:>6.3f} {r['slots']:>6.2f} ", end="")
        print(f"{cost} {r['search_steps']:>6}", end="")
        if "diff" in r:
            diff = f"{r['diff']:+.3f} +- {r['diff_ci95']:.3f}"
            print(f" {diff:>19} {r['p_ttest']:>8.2g} {r['p_sign']:>8.2g}", end="")
        print()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eval.baselines", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run", type=input_dir, action="append", default=[],
        help="training or design output folder whose best sequence is compared (optional, may be "
        "repeated); its manifest and scenario are the defaults of the two flags below",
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
        "--evals", type=positive_int, default=2,
        help="environments that score each sequence inside a search (default 2)",
    )  # fmt: skip
    parser.add_argument(
        "--score-envs", type=positive_int, default=32,
        help="fresh environments on which every method's sequence is scored for the table (default 32)",
    )  # fmt: skip
    parser.add_argument(
        "--excitation-slots", type=positive_int, default=None,
        help="slots of the standard excitations (default: the manifest's max_slots)",
    )  # fmt: skip
    parser.add_argument(
        "--excitation-budget-s", type=positive_float, default=20.0,
        help="thruster on-time of the standard excitations, s at full output over all thrusters (default 20)",
    )  # fmt: skip
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the searches and the environments")
    parser.add_argument(
        "--paired", action="store_true",
        help="also every method against the first --run on the same environments: the mean difference "
        "in return with its 95%% interval, and the p-values of the paired t-test and the sign test",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    args = parser.parse_args(argv)
    if args.paired and not args.run:
        parser.error("--paired compares with the first --run: give one")
    try:
        manifest = None if args.manifest is None else load_manifest(args.manifest)
        scenario = None if args.scenario is None else load_scenario(args.scenario)
        resolved = [folder.resolve() for folder in args.run]
        twice = [args.run[k] for k, folder in enumerate(resolved) if folder in resolved[:k]]
        if twice:
            raise RunError(f"--run: {twice[0]} is given twice (it would be one row)")
        sequences = {}
        for folder in args.run:  # each run must share the flags' (or else the first run's) files
            run = load_run(folder, need=("config.json", "best_sequence.json"))
            for flag, given, wanted, own in (
                ("--manifest", args.manifest, manifest, run.manifest),
                ("--scenario", args.scenario, scenario, run.scenario),
            ):
                if wanted is None or Path(wanted.source).resolve() == Path(own.source).resolve():
                    continue
                if given is not None:
                    raise RunError(f"{flag} {given}: the run {folder} was trained with {own.source}")
                raise RunError(f"the runs {args.run[0]} and {folder} differ in {flag[2:]}: "
                               f"{wanted.source} and {own.source}")  # fmt: skip
            manifest, scenario = manifest or run.manifest, scenario or run.scenario
            sequences[str(folder)] = run.sequence
        manifest, scenario = manifest or load_manifest("deployer"), scenario or load_scenario("speed")
        rows = run_baselines(args, manifest, scenario, sequences)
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
