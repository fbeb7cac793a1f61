"""``train``: training frames per second, and the wall time until the deterministic policy's sequence
first identifies every configuration (mean F1 = 1 on 8 fresh evaluation environments, open loop),
for our stack (TorchRL PPO on ``DeployerEnv`` x16) and for Stable-Baselines3's PPO on the
paper-style reference environment, same seed, same Table 1 values, the same frames per update
(``--n-steps`` per environment x 16 for us, x 16 in SB3's single environment), each within
``--budget-s`` seconds of training. This benchmark's own evaluation is not counted; our
trainer's evaluation after every update is, as part of training: here on 8 environments and
without the policy's draws (``eval_envs=8, eval_draws=0``, as docs/BENCHMARKS.md measured it).
"""

from __future__ import annotations

import time

import torch

from eval.bench.reference_env import ReferenceDeployerEnv
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario


def measure(args) -> dict:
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


def report(result: dict) -> None:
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
