"""``design``: the wall time of ``python -m agents.design`` (its flags in ``--design-args``) on a
training run's manifest and scenario, against the time PPO took to that run's best sequence: one
update of ``agents.train`` at the run's steps per environment (2048 at Table 1; one process, as
``update`` measures it) timed in the same run,
times the updates the run took to its best (``best_update`` of its ``summary.json``). The update is
timed from the start of the run, as ``update`` times a first update (so it includes starting the
trainer), with its evaluation on 8 environments without draws (the Table 1 runs evaluated 7
candidates on 32: at most 6 s an update more). Both on ``--threads`` torch threads; the design's
time is the whole command's (the optimisation, the choice of the sequence, its classifier and
figures), its best return on its own scoring environments.
"""

from __future__ import annotations

import argparse
import json
import time

from eval.bench.update import measure as update_measure


def measure(args) -> dict:
    """Wall time of ``agents.design`` and of one Table 1 update on ``args.ppo_run``'s manifest and
    scenario, and PPO's time to the run's best: that update's time x its best update."""
    import shlex
    import tempfile
    from pathlib import Path

    from agents.design import build_parser as design_parser
    from agents.design import design
    from agents.run_folder import RunFolder

    run = Path(args.ppo_run)
    try:
        config = json.loads((run / "config.json").read_text())
        best_update = json.loads((run / "summary.json").read_text())["best_update"]
        manifest, scenario, seed = config["manifest"], config["scenario"], config["seed"]
        n_steps, num_envs = config["ppo"]["n_steps"], config["num_envs"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"--ppo-run {run}: not a finished training run ({err!r})") from None
    if num_envs != 16:
        raise ValueError(
            f"--ppo-run {run}: trained {num_envs} environments; the timed update has Table 1's 16"
        )
    flags = shlex.split(args.design_args)
    reserved = sorted(
        {"--manifest", "--scenario", "--out", "-h", "--help"} & {f.split("=")[0] for f in flags}
    )
    if reserved:
        raise ValueError(f"--design-args: {', '.join(reserved)} is set by the benchmark (the run's own)")
    with tempfile.TemporaryDirectory() as out:
        try:
            parsed = design_parser().parse_args(
                [*flags, "--manifest", manifest, "--scenario", scenario, "--out", out, "--no-progress"]
            )
        except SystemExit:  # argparse has printed what it refused
            raise ValueError(f"--design-args {args.design_args!r}: not flags of agents.design") from None
        start = time.perf_counter()
        designed = design(parsed, RunFolder(Path(out)))
        design_s = time.perf_counter() - start
    update = update_measure(argparse.Namespace(
        manifests=[manifest], backends=["local"], collectors=[1], updates=1, n_steps=n_steps,
        scenario=scenario, seed=seed, threads=args.threads, port=10003,
    ))["rows"][0]  # fmt: skip
    ppo_s = update["mean_update_s"] * best_update
    return {"benchmark": "design", "run": str(run), "manifest": update["manifest"],
            "scenario": Path(config["scenario"]).stem, "design_args": args.design_args,
            "torch_threads": args.threads, "design_s": design_s,
            "design_best_eval_return": designed["best_eval_return"], "update_s": update["mean_update_s"],
            "best_update": best_update, "ppo_s": ppo_s, "ratio": design_s / ppo_s}  # fmt: skip


def report(result: dict) -> None:
    print(
        f"design benchmark: agents.design {result['design_args'] or '(defaults)'} against PPO's time to "
        f"the best of {result['run']}, torch threads {result['torch_threads']}"
    )
    print(f"{'manifest':<12} {'scenario':<9} {'design s':>9} {'update s':>9} {'best update':>12} "
          f"{'PPO s':>7} {'design/PPO':>11}")  # fmt: skip
    print(
        f"{result['manifest']:<12} {result['scenario']:<9} {result['design_s']:>9.0f} "
        f"{result['update_s']:>9.0f} {result['best_update']:>12} {result['ppo_s']:>7.0f} "
        f"{result['ratio']:>11.3f}"
    )
