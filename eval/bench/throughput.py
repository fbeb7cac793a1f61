"""Benchmarks, each measured against its peer in the same run.

    python -m eval.bench sim [--json] [--threads 2] [--batches 1,16,256,4096] [--device cpu]
    python -m eval.bench env [--json] [--threads 2] [--num-envs 1,16,64,256] [--steps 10]
                             [--manifest deployer] [--modes exact,incremental]
    python -m eval.bench train [--json] [--budget-s 600] [--n-steps 20]
    python -m eval.bench update [--json] [--manifests deployer,deployer6] [--collectors 1,2]
                                [--updates 1] [--threads 1]
    python -m eval.bench design --ppo-run RUN [--json] [--design-args "..."] [--threads 1]

``sim``: simulated spacecraft-seconds per wall-second of the torch simulator at several batch sizes
(the eager step and, on the CPU, the fused one),
and of the plain per-spacecraft numpy RK4 loop of the same model (``eval.bench.numpy_sim``), on the
reference deployer with every actuator active (thrusters, wheels and magnetorquers), float64,
at the manifest's step (0.1 s), gyro sampled every step.

``env``: environment steps per second of ``DeployerEnv`` (TorchRL, batched) at several numbers of
environments, on ``--manifest``, in two modes (``--modes``): ``exact`` (exact k-means in float64 and
the eager simulator step: the tslearn-equal path) and ``incremental`` (the shipped default:
incremental k-means in float32 and the fused step); and of the paper-style reference environment
(``eval.bench.reference_env``: numpy one spacecraft at a time, tslearn k-means every step), on the
default scenario, uniform random actions from a fixed seed, ``--steps`` steps each (10 = one full
episode, so every series length of an episode is clustered), finished environments reset as a
collector would. The time is split into simulation, clustering and the rest; the first step, which
compiles the fused step where inductor's cache does not hold it yet, is timed on its own.

``update``: the wall time of Table 1 updates (2048 steps x 16 environments = 32,768 frames,
collection and PPO update together) of ``python -m agents.train`` on each manifest, with the
environments in this process and split over collector worker processes (``--collectors``), each
process on ``--threads`` torch threads. The first update is timed from the start of the run, so
it includes building the environments, starting the workers and compiling the fused step. The
trainer's evaluation after the update is that of 8 environments without the policy's draws
(``eval_envs=8, eval_draws=0``, as docs/BENCHMARKS.md measured it); the default (7 sequences on 32
environments) adds at most 6 s an update on ``deployer`` (0.82 s a 10-slot sequence).

``design``: the wall time of ``python -m agents.design`` (its flags in ``--design-args``) on a
training run's manifest and scenario, against the time PPO took to that run's best sequence: one
update of ``agents.train`` at the run's steps per environment (2048 at Table 1; one process, as
``update`` measures it) timed in the same run,
times the updates the run took to its best (``best_update`` of its ``summary.json``). The update is
timed from the start of the run, as ``update`` times a first update (so it includes starting the
trainer), with its evaluation on 8 environments without draws (the Table 1 runs evaluated 7
candidates on 32: at most 6 s an update more). Both on ``--threads`` torch threads; the design's
time is the whole command's (the optimisation, the choice of the sequence, its classifier and
figures), its best return on its own scoring environments.

``train``: training frames per second, and the wall time until the deterministic policy's sequence
first identifies every configuration (mean F1 = 1 on 8 fresh evaluation environments, open loop),
for our stack (TorchRL PPO on ``DeployerEnv`` x16) and for Stable-Baselines3's PPO on the
paper-style reference environment, same seed, same Table 1 values, the same frames per update
(``--n-steps`` per environment x 16 for us, x 16 in SB3's single environment), each within
``--budget-s`` seconds of training. This benchmark's own evaluation is not counted; our
trainer's evaluation after every update is, as part of training: here on 8 environments and
without the policy's draws (``eval_envs=8, eval_draws=0``, as docs/BENCHMARKS.md measured it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import platform
import sys
import time

import numpy as np
import torch

from agents.distributed import tcp_port
from eval.bench.numpy_sim import NumpySpacecraft
from eval.bench.reference_env import ReferenceDeployerEnv
from vecsim.episodes.core import BatchedSimulator
from vecsim.episodes.labellers import IncrementalClusterer, KMeansClusterer
from vecsim.inputs.action import ActionLayout, thruster_about
from vecsim.inputs.cli import (
    bounded_float,
    bounded_int,
    device,
    number_list,
    positive_float,
    positive_int,
    seed_int,
)
from vecsim.inputs.limits import MAX_SPACECRAFT
from vecsim.inputs.manifest import ManifestError, load_manifest
from vecsim.inputs.scenario import MODES, ScenarioError, load_scenario
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import run_slot


def bench_action(manifest) -> np.ndarray:
    """One slot with every actuator in use (A,): the +pitch thruster at 60% duty and the -yaw one
    at 30% (through PWM and the valve model), the wheels at 1, -0.5, 0.25, 0.8 (repeated) of the
    supply voltage, the rods at 1, -1, 0.5 of the maximum dipole."""
    layout = ActionLayout.of(manifest)
    action = np.zeros(layout.size)
    action[thruster_about(manifest, "+y")], action[thruster_about(manifest, "-z")] = 0.6, 0.3
    action[layout.wheels] = np.resize([1.0, -0.5, 0.25, 0.8], layout.n_wheels)
    action[layout.magnetorquers] = [1.0, -1.0, 0.5]
    return action


def _best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_torch_sim(
    manifest, batch: int, steps: int, device: str, repeats: int, fused: bool = False
) -> float:
    """Spacecraft-seconds per wall-second of ``vecsim`` for ``batch`` spacecraft (the eager or the
    fused step; the warm-up run compiles the fused one)."""
    g = torch.Generator().manual_seed(0)
    realisation = draw_realisation(manifest, (batch,), g, device=device)
    configs = manifest.configurations
    inertia = torch.stack(
        [torch.as_tensor(configs[b % len(configs)].massprops.inertia) for b in range(batch)]
    )
    plant = Plant.build(manifest, inertia.to(device), realisation)
    action = torch.tensor(bench_action(manifest), dtype=torch.float64, device=device)
    state = initial_state(plant, realisation.omega0)

    def run():
        run_slot(plant, state, action, steps, 1, fused=fused)
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    run()  # warm-up
    wall = _best_of(repeats, run)
    return batch * steps * plant.dt / wall


def bench_numpy_sim(manifest, batch: int, steps: int, repeats: int) -> float:
    """Spacecraft-seconds per wall-second of the numpy loop, one spacecraft after another."""
    rng = np.random.default_rng(0)
    configs = manifest.configurations
    crafts = [
        NumpySpacecraft(
            manifest,
            configs[b % len(configs)].massprops.inertia,
            1 + 0.02 * rng.standard_normal(manifest.n_thrusters),
            1 + 0.02 * rng.standard_normal(manifest.n_wheels),
            1 + 0.05 * rng.standard_normal(3),
            1e-3 * rng.standard_normal(3),
        )
        for b in range(batch)
    ]
    action = bench_action(manifest)

    def run():
        for craft in crafts:
            craft.reset(np.zeros(3))
            craft.run_slot(action, steps)

    wall = _best_of(repeats, run)
    return batch * steps * manifest.simulation.dt / wall


def sim(args) -> dict:
    manifest = load_manifest(args.manifest)
    steps = round(args.seconds / manifest.simulation.dt)
    if steps < 1:
        raise ValueError(
            f"--seconds {args.seconds:g} is less than one simulation step of {manifest.simulation.dt} s"
        )
    if max(args.batches) > MAX_SPACECRAFT or args.numpy_batch > MAX_SPACECRAFT:
        raise ValueError(f"--batches and --numpy-batch must be at most {MAX_SPACECRAFT:,} spacecraft")
    numpy_rate = bench_numpy_sim(manifest, args.numpy_batch, steps, args.repeats)
    rows = []
    for batch in args.batches:
        rate = bench_torch_sim(manifest, batch, steps, args.device, args.repeats)
        row = {"batch": batch, "torch_sc_s_per_s": rate, "speedup_vs_numpy": rate / numpy_rate}
        if args.device == "cpu":  # the fused step is the CPU's (vecsim.episodes.core)
            fused = bench_torch_sim(manifest, batch, steps, args.device, args.repeats, fused=True)
            row.update(fused_sc_s_per_s=fused, fused_speedup_vs_numpy=fused / numpy_rate)
        rows.append(row)
    return {
        "benchmark": "sim",
        "manifest": manifest.name,
        "simulated_seconds_per_run": steps * manifest.simulation.dt,
        "dt": manifest.simulation.dt,
        "dtype": "float64",
        "device": args.device,
        "torch_threads": torch.get_num_threads(),
        "numpy_sc_s_per_s": numpy_rate,
        "numpy_batch": args.numpy_batch,
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch": torch.__version__,
    }


def print_sim(result: dict) -> None:
    print(
        f"sim benchmark: {result['manifest']}, dt {result['dt']} s, {result['dtype']}, device "
        f"{result['device']}, torch threads {result['torch_threads']}, "
        f"{result['simulated_seconds_per_run']:.0f} s simulated per run, best of repeats"
    )
    print(
        f"numpy per-spacecraft loop: {result['numpy_sc_s_per_s']:,.0f} spacecraft-s/s "
        f"(measured over {result['numpy_batch']} spacecraft; a loop, so independent of batch)"
    )
    print(f"{'batch':>6} {'torch sc-s/s':>14} {'x numpy':>9} {'fused sc-s/s':>14} {'x numpy':>9}")
    for row in result["rows"]:
        fused = (
            f"{row['fused_sc_s_per_s']:>14,.0f} {row['fused_speedup_vs_numpy']:>9.1f}"
            if "fused_sc_s_per_s" in row
            else f"{'-':>14} {'-':>9}"
        )
        print(f"{row['batch']:>6} {row['torch_sc_s_per_s']:>14,.0f} {row['speedup_vs_numpy']:>9.1f} {fused}")


class Timed:
    """A simulator or clusterer that counts the wall time spent in its ``method``; every other
    attribute is the wrapped object's."""

    def __init__(self, inner, method: str):
        self.inner, self.method, self.seconds = inner, method, 0.0

    def __getattr__(self, name):
        attr = getattr(self.inner, name)
        if name != self.method:
            return attr

        def timed(*args, **kwargs):
            start = time.perf_counter()
            out = attr(*args, **kwargs)
            self.seconds += time.perf_counter() - start
            return out

        return timed


def _random_actions(low: torch.Tensor, high: torch.Tensor, shape: tuple, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return low + (high - low) * torch.rand(*shape, low.numel(), generator=g, dtype=torch.float64)


def bench_deployer_env(num_envs: int, steps: int, scenario: str, manifest: str, mode: str, seed: int) -> dict:
    """Environment steps per second of ``DeployerEnv`` with ``num_envs`` environments: ``mode``
    "exact" is the tslearn-equal path (exact k-means in float64, the eager simulator step),
    "incremental" the shipped default (incremental k-means in float32, the fused step). The first
    step, which compiles the fused step where it is not cached yet, is timed on its own."""

    from vecsim.envs.torchrl import DeployerEnv

    scenario = load_scenario(scenario)
    exact = mode == "exact"
    settings = dataclasses.replace(scenario.classifier, mode=mode, dtype="float64" if exact else "float32")
    scenario = dataclasses.replace(scenario, classifier=settings)
    clusterer = (KMeansClusterer if exact else IncrementalClusterer)(settings)
    simulator, clusterer = Timed(BatchedSimulator(fused=not exact), "run_slot"), Timed(clusterer, "labels")
    env = DeployerEnv(
        num_envs=num_envs, manifest=manifest, scenario=scenario, seed=seed, simulator=simulator,
        clusterer=clusterer,
    )  # fmt: skip
    actions = _random_actions(env.core.low, env.core.high, (steps, num_envs), seed).float()
    start = time.perf_counter()
    env.reset()
    env.step(env.reset().set("action", actions[0]))
    first = time.perf_counter() - start
    simulator.seconds = clusterer.seconds = 0.0
    env.set_seed(seed)
    td = env.reset()
    start = time.perf_counter()
    for k in range(steps):
        td["action"] = actions[k]
        out, td = env.step_and_maybe_reset(td)
    wall = time.perf_counter() - start
    return {
        "mode": mode,
        "first_step_s": first,
        **_row(f"DeployerEnv x{num_envs} {mode}", num_envs * steps, wall, simulator, clusterer),
    }


def bench_reference_env(steps: int, scenario: str, manifest: str, seed: int) -> dict:
    """Steps per second of the numpy + tslearn reference environment (one environment)."""
    env = ReferenceDeployerEnv(manifest=manifest, scenario=scenario, seed=seed)
    env.reset(seed=seed)
    actions = _random_actions(env.core.low, env.core.high, (steps,), seed).numpy()
    env.step(actions[0])  # compiles tslearn's numba kernels outside the timing
    core = env.core
    simulator, clusterer = Timed(core.simulator, "run_slot"), Timed(core.clusterer, "labels")
    core.simulator, core.clusterer = simulator, clusterer
    env.reset(seed=seed)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[k])
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - start
    return {"mode": "exact", **_row("reference (numpy + tslearn)", steps, wall, simulator, clusterer)}


def _row(name: str, env_steps: int, wall: float, simulator: Timed, clusterer: Timed) -> dict:
    sim, cls = simulator.seconds, clusterer.seconds
    return {
        "env": name,
        "env_steps": env_steps,
        "wall_s": wall,
        "steps_per_s": env_steps / wall,
        "simulation_frac": sim / wall,
        "clustering_frac": cls / wall,
        "other_frac": max(0.0, 1.0 - (sim + cls) / wall),
    }


def env(args) -> dict:
    reference = bench_reference_env(args.steps, args.scenario, args.manifest, args.seed)
    rows = [reference]
    for n in args.num_envs:
        for mode in args.modes:
            row = bench_deployer_env(n, args.steps, args.scenario, args.manifest, mode, args.seed)
            row["x_reference"] = row["steps_per_s"] / reference["steps_per_s"]
            rows.append(row)
    return {
        "benchmark": "env",
        "scenario": args.scenario,
        "manifest": load_manifest(args.manifest).name,
        "steps": args.steps,
        "torch_threads": torch.get_num_threads(),
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch": torch.__version__,
    }


def print_env(result: dict) -> None:
    print(
        f"env benchmark: {result['manifest']}, scenario {result['scenario']}, {result['steps']} steps "
        f"per run (one episode), random actions, torch threads {result['torch_threads']}"
    )
    print(
        f"{'environment':<32} {'steps/s':>9} {'x ref':>7} {'sim':>6} {'cluster':>8} {'other':>6} "
        f"{'first step s':>13}"
    )
    for row in result["rows"]:
        ratio = f"{row['x_reference']:.1f}" if "x_reference" in row else "1.0"
        first = f"{row['first_step_s']:.1f}" if "first_step_s" in row else "-"
        print(
            f"{row['env']:<32} {row['steps_per_s']:>9.2f} {ratio:>7} {row['simulation_frac']:>6.0%} "
            f"{row['clustering_frac']:>8.0%} {row['other_frac']:>6.0%} {first:>13}"
        )


def bench_train(args) -> dict:
    """Time to a sequence with F1 = 1, ours against SB3 on the reference environment."""
    import tempfile
    from pathlib import Path

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.candidates import identifying_sequence, policy_actions
    from agents.config import make_run_config
    from agents.trainer import train
    from vecsim.episodes.core import DeployerCore

    config = make_run_config(scenario=args.scenario, num_envs=16, n_steps=args.n_steps, seed=args.seed,
                             total_frames=10**9, threads=args.threads, eval_envs=8, eval_draws=0)  # fmt: skip
    manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
    rows = []

    def evaluate(name, frames, train_wall, actions_of):
        evaluator = DeployerCore(manifest, scenario, 8, seed=args.seed + 1)
        _, score = identifying_sequence(policy_actions(actions_of, evaluator), evaluator)
        rows.append({"stack": name, "frames": frames, "train_s": train_wall, "f1": score["f1"]})
        return score["f1"] >= 1.0 - 1e-12

    # ours
    clock = {"train": 0.0, "mark": time.perf_counter()}

    def on_update(update, frames, net):
        clock["train"] += time.perf_counter() - clock["mark"]
        done = evaluate("ours", frames, clock["train"], net) or clock["train"] > args.budget_s
        clock["mark"] = time.perf_counter()
        return done

    with tempfile.TemporaryDirectory() as out:
        train(config, Path(out), progress=False, on_update=on_update)

    # Stable-Baselines3 on the reference environment
    env = ReferenceDeployerEnv(scenario=scenario, seed=args.seed)
    ppo = config.ppo
    model = PPO(
        "MlpPolicy", env, n_steps=ppo.n_steps * 16, batch_size=ppo.batch_size,
        learning_rate=ppo.learning_rate, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range, ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm, n_epochs=ppo.n_epochs, seed=args.seed, device="cpu",
    )  # fmt: skip

    def sb3_actions(slots: torch.Tensor):
        actions, _ = model.predict(slots.numpy(), deterministic=True)
        return (torch.as_tensor(actions),)

    class Stop(BaseCallback):
        def __init__(self):
            super().__init__()
            self.train_s, self.mark, self.stop = 0.0, time.perf_counter(), False

        def _on_rollout_start(self) -> None:
            if self.num_timesteps == 0:
                return
            self.train_s += time.perf_counter() - self.mark
            self.stop = evaluate("sb3-reference", self.num_timesteps, self.train_s, sb3_actions)
            self.mark = time.perf_counter()

        def _on_step(self) -> bool:
            elapsed = self.train_s + time.perf_counter() - self.mark
            return not self.stop and elapsed < args.budget_s

    model.learn(total_timesteps=10**9, callback=Stop())
    summary = {}
    for stack in ("ours", "sb3-reference"):
        mine = [r for r in rows if r["stack"] == stack]
        hit = next((r for r in mine if r["f1"] >= 1.0 - 1e-12), None)
        last = mine[-1] if mine else {"frames": 0, "train_s": float("nan"), "f1": float("nan")}
        summary[stack] = {
            "frames_per_s": last["frames"] / last["train_s"] if mine else float("nan"),
            "time_to_f1_s": hit["train_s"] if hit else None,
            "frames_to_f1": hit["frames"] if hit else None,
            "updates": len(mine),
            "best_f1": max((r["f1"] for r in mine), default=float("nan")),
        }
    return {"benchmark": "train", "budget_s": args.budget_s, "n_steps": args.n_steps, "rows": rows,
            "summary": summary, "torch_threads": torch.get_num_threads()}  # fmt: skip


def print_train(result: dict) -> None:
    print(
        f"train benchmark: budget {result['budget_s']} s of training per stack, "
        f"{result['n_steps']} steps x 16 per update, torch threads {result['torch_threads']}"
    )
    print(
        f"{'stack':<16} {'frames/s':>9} {'updates':>8} {'best F1':>8} {'time to F1=1':>13} "
        f"{'frames to F1=1':>15}"
    )
    for stack, s in result["summary"].items():
        reach = f"{s['time_to_f1_s']:.0f} s" if s["time_to_f1_s"] is not None else "not reached"
        frames = str(s["frames_to_f1"]) if s["frames_to_f1"] is not None else "-"
        print(
            f"{stack:<16} {s['frames_per_s']:>9.2f} {s['updates']:>8} {s['best_f1']:>8.3f} {reach:>13} "
            f"{frames:>15}"
        )


def bench_update(args) -> dict:
    """Wall time of Table 1 updates (n_steps 2048 per environment, 16 environments: 32,768 frames
    each) of our trainer on each manifest, collector backend and number of collector workers, and
    what the distributed backend sends per update (``transfer_bytes``)."""
    import tempfile
    from pathlib import Path

    from agents.config import make_run_config
    from agents.distributed import Distributed
    from agents.trainer import train

    logging.getLogger("torchrl").setLevel(logging.ERROR)  # reset by torchrl's imports; warnings break --json
    rows = []
    for manifest in args.manifests:
        for backend in args.backends:
            for collectors in args.collectors:
                config = make_run_config(
                    scenario=args.scenario, manifest=manifest, num_envs=16, seed=args.seed,
                    n_steps=args.n_steps, total_frames=16 * args.n_steps * args.updates,
                    num_collectors=collectors, threads=args.threads, eval_envs=8, eval_draws=0,
                )  # fmt: skip
                marks = [time.perf_counter()]

                def on_update(update, frames, net, marks=marks):
                    marks.append(time.perf_counter())
                    return False

                how = Distributed(port=args.port) if backend == "distributed" else None
                with tempfile.TemporaryDirectory() as out:
                    summary = train(config, Path(out), progress=False, on_update=on_update, distributed=how)
                walls = [b - a for a, b in zip(marks, marks[1:])]
                rows.append({"manifest": load_manifest(manifest).name, "backend": backend,
                             "collectors": collectors, "frames_per_update": config.frames_per_update,
                             "update_s": walls, "mean_update_s": sum(walls) / len(walls),
                             "frames_per_s": config.frames_per_update * len(walls) / sum(walls),
                             "final_f1": summary["f1"], "slots": summary["slots"],
                             **(transfer_bytes(config) if backend == "distributed" else {})})  # fmt: skip
    return {"benchmark": "update", "scenario": args.scenario, "torch_threads": args.threads, "rows": rows}


def bench_design(args) -> dict:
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
    update = bench_update(argparse.Namespace(
        manifests=[manifest], backends=["local"], collectors=[1], updates=1, n_steps=n_steps,
        scenario=scenario, seed=seed, threads=args.threads, port=10003,
    ))["rows"][0]  # fmt: skip
    ppo_s = update["mean_update_s"] * best_update
    return {"benchmark": "design", "run": str(run), "manifest": update["manifest"],
            "scenario": Path(config["scenario"]).stem, "design_args": args.design_args,
            "torch_threads": args.threads, "design_s": design_s,
            "design_best_eval_return": designed["best_eval_return"], "update_s": update["mean_update_s"],
            "best_update": best_update, "ppo_s": ppo_s, "ratio": design_s / ppo_s}  # fmt: skip


def print_design(result: dict) -> None:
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


def transfer_bytes(config) -> dict:
    """What the distributed backend sends per update for ``config``: every worker's rollout (the
    tensors of its TensorDict, E / N environments x n_steps) to the trainer, and the policy's
    weights to every worker, in bytes, summed over the workers; measured on a one-step rollout of
    one worker's environments."""
    from tensordict import TensorDict
    from torchrl.collectors import Collector

    from agents.ppo import make_actor
    from vecsim.envs.torchrl import DeployerEnv

    per = config.num_envs // config.num_collectors
    env = DeployerEnv(per, config.manifest, config.scenario, seed=config.seed)
    actor = make_actor(1, env.action_spec.shape[-1], config.ppo)
    collector = Collector(
        env, actor, frames_per_batch=per, total_frames=per, auto_register_policy_transforms=False
    )
    step = next(iter(collector))  # its ("collector", "traj_ids") travel too
    collector.shutdown()
    workers = config.num_collectors
    return {"rollout_bytes": tensor_bytes(step) * config.ppo.n_steps * workers,
            "weights_bytes": tensor_bytes(TensorDict.from_module(actor)) * workers}  # fmt: skip


def tensor_bytes(td) -> int:
    """Bytes of every tensor in the TensorDict ``td``."""
    return sum(v.numel() * v.element_size() for v in td.values(True, True))


def print_update(result: dict) -> None:
    print(
        f"update benchmark: Table 1 updates of {result['rows'][0]['frames_per_update']:,} frames "
        f"(16 environments), scenario {result['scenario']}, torch threads {result['torch_threads']} "
        "per process; the first update counts from the start of the run"
    )
    heads = f"{'workers':>7} {'updates':>8} {'first s':>8} {'s per update':>13} {'frames/s':>9}"
    print(f"{'manifest':<12} {'backend':<12} {heads} {'sent MB/update':>15}")
    for row in result["rows"]:
        sent = (row["rollout_bytes"] + row["weights_bytes"]) / 1e6 if "rollout_bytes" in row else 0.0
        print(
            f"{row['manifest']:<12} {row['backend']:<12} {row['collectors']:>7} {len(row['update_s']):>8} "
            f"{row['update_s'][0]:>8.0f} {row['mean_update_s']:>13.0f} {row['frames_per_s']:>9.1f} "
            f"{sent:>15.2f}"
        )


def _names(text: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    if not names:
        raise argparse.ArgumentTypeError(f"must name at least one manifest, got {text!r}")
    return names


def _backends(text: str) -> list[str]:
    backends = [b for b in text.split(",") if b]
    if not backends or set(backends) - {"local", "distributed"}:
        raise argparse.ArgumentTypeError(f"must be among local,distributed, got {text!r}")
    return backends


def _modes(text: str) -> list[str]:
    modes = [m for m in text.split(",") if m]
    if not modes or set(modes) - set(MODES):
        raise argparse.ArgumentTypeError(f"must be among {','.join(MODES)}, got {text!r}")
    return modes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="benchmark", required=True)
    p = sub.add_parser("sim", help="simulator throughput against the numpy per-spacecraft loop")
    p.add_argument("--manifest", default="deployer", help="manifest file or shipped name (default deployer)")
    p.add_argument("--batches", type=number_list(int), default=[1, 16, 256, 4096], help="torch batch sizes")
    p.add_argument(
        "--numpy-batch", type=positive_int, default=16, help="spacecraft the numpy loop runs (default 16)"
    )
    p.add_argument(
        "--seconds", type=bounded_float(3600.0), default=5.0, help="simulated seconds per run (default 5)"
    )
    p.add_argument("--repeats", type=positive_int, default=3, help="runs per measurement; the best is kept")
    p.add_argument("--threads", type=positive_int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--device", type=device, default="cpu", help="torch device (default cpu)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("update", help="wall time of a Table 1 update on each manifest")
    p.add_argument(
        "--manifests", type=_names, default=["deployer", "deployer6"],
        help="comma-separated manifests (default deployer,deployer6)",
    )  # fmt: skip
    p.add_argument(
        "--collectors", type=number_list(int), default=[1, 2],
        help="numbers of collector workers, comma-separated (agents.train --num-collectors; default 1,2)",
    )  # fmt: skip
    p.add_argument(
        "--backends", type=_backends, default=["local"],
        help="collector backends, comma-separated: local, distributed (agents.train --collector-backend; "
        "default local)",
    )  # fmt: skip
    p.add_argument(
        "--port", type=tcp_port, default=10003, help="the distributed backend's --master-port (default 10003)"
    )
    p.add_argument("--updates", type=bounded_int(100), default=1, help="updates per row (default 1)")
    p.add_argument(
        "--n-steps",
        type=bounded_int(2048),
        default=2048,
        help="steps per environment per update (default 2048)",
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the runs")
    p.add_argument(
        "--threads", type=positive_int, default=1,
        help="torch threads of each process (agents.train --threads; default 1)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("design", help="agents.design's wall time against PPO's time to a run's best")
    p.add_argument(
        "--ppo-run", required=True, help="finished training run: its manifest, scenario, best update"
    )
    p.add_argument(
        "--design-args", default="", help="flags of agents.design, quoted as one (default: its defaults)"
    )
    p.add_argument(
        "--threads", type=positive_int, default=1,
        help="torch threads of the design and of the update (agents.train --threads; default 1)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("train", help="time to an F1 = 1 sequence: ours against SB3 on the reference env")
    p.add_argument(
        "--budget-s", type=positive_float, default=600.0, help="training seconds per stack (default 600)"
    )
    p.add_argument(
        "--n-steps", type=positive_int, default=20, help="steps per environment per update (default 20)"
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of both runs")
    p.add_argument("--threads", type=positive_int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("env", help="environment steps per second against the reference environment")
    p.add_argument(
        "--num-envs", type=number_list(int), default=[1, 16, 64, 256], help="DeployerEnv batch sizes"
    )
    p.add_argument(
        "--steps", type=bounded_int(1000), default=10, help="steps per run (default 10, one episode)"
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--manifest", default="deployer", help="manifest file or shipped name (default deployer)")
    p.add_argument(
        "--modes",
        type=_modes,
        default=list(MODES),
        help="clusterer modes, comma-separated (default exact,incremental)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the actions and the environments")
    p.add_argument("--threads", type=positive_int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would mix into stdout
    torch.set_num_threads(args.threads)
    run, show = {"sim": (sim, print_sim), "env": (env, print_env), "train": (bench_train, print_train),
                 "update": (bench_update, print_update),
                 "design": (bench_design, print_design)}[args.benchmark]  # fmt: skip
    try:
        result = run(args)
    except (ManifestError, ScenarioError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        show(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
