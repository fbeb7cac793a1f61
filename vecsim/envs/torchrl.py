"""``DeployerEnv``: the batched TorchRL environment over ``vecsim.episodes.core.DeployerCore``.

Spec (paper 2.7 and 3.1; the physics and the reward are in ``vecsim/episodes/core.py``):

* batch size (E,): ``num_envs`` environments, each holding every candidate configuration times
  ``realisations`` noisy spacecraft;
* observation (E, 1) float32: the number of slots taken, 0 to ``max_slots`` (the agent never sees
  the spacecraft's state);
* action (E, N + M + 3) float32: thruster duties in [0, 1], wheel voltages and magnetorquer dipoles
  in [-1, 1] (times the supply voltage and the maximum dipole); clipped inside the environment;
* reward (E, 1) float32: paper Eq. 11; its terms ``f1``, ``thruster_cost`` and ``wheel_cost``
  (E, 1) ride along with the observation so that they can be logged (``C_t`` is 1 per step), as
  does ``episode_return`` (E, 1), the reward summed since the episode began, so that an episode's
  return is known where it ends even when it began in an earlier rollout;
* done, terminated, truncated (E, 1) bool: see ``vecsim.episodes.core``; the scenario's
  ``episode.labelling`` says which convention a run uses.

Partial resets: ``reset`` with a ``"_reset"`` mask restarts only those environments.
``restore(snapshot)`` carries on episodes saved by ``DeployerCore.snapshot``: the next full reset
(a new collector's first) keeps them instead of starting new ones.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from vecsim.episodes.core import DeployerCore
from vecsim.inputs.manifest import Manifest, load_manifest
from vecsim.inputs.scenario import Scenario, load_scenario

LOGGED = ("f1", "thruster_cost", "wheel_cost", "episode_return")


class DeployerEnv(EnvBase):
    """Batched deployer environment (module docstring). ``manifest`` and ``scenario``: objects,
    files or shipped names. ``first_env``: where this batch starts in a larger one split over
    processes; environment e draws the random numbers of environment first_env + e.
    ``simulator``, ``clusterer``: passed to ``DeployerCore`` (default: the batched torch ones).
    ``step_counter``: a (1,) int64 tensor, possibly in shared memory, to which every step adds
    ``num_envs`` (a progress bar in another thread or process reads it)."""

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 16,
        manifest: Manifest | str = "deployer",
        scenario: Scenario | str = "speed",
        seed: int = 0,
        device="cpu",
        first_env: int = 0,
        simulator=None,
        clusterer=None,
        step_counter: torch.Tensor | None = None,
    ):
        manifest, scenario = load_manifest(manifest), load_scenario(scenario)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.core = DeployerCore(
            manifest, scenario, num_envs, seed=seed, device=device, first_env=first_env,
            simulator=simulator, clusterer=clusterer,
        )  # fmt: skip
        self.step_counter = step_counter
        self._keep_episodes = False
        shape = (num_envs, 1)
        low, high = self.core.low.cpu(), self.core.high.cpu()
        n_act = low.numel()
        self.observation_spec = Composite(
            observation=Bounded(low=0.0, high=float(self.core.max_slots), shape=shape, dtype=torch.float32),
            **{term: Unbounded(shape=shape, dtype=torch.float32) for term in LOGGED},
            shape=(num_envs,),
        )
        self.action_spec = Bounded(
            low=low.float().expand(num_envs, n_act), high=high.float().expand(num_envs, n_act),
            shape=(num_envs, n_act), dtype=torch.float32,
        )  # fmt: skip
        self.reward_spec = Unbounded(shape=shape, dtype=torch.float32)
        flag = Categorical(2, shape=shape, dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(num_envs,)
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1)
        if mask is None and self._keep_episodes:  # restored episodes go on; ended ones restart
            mask = self.core.needs_reset.clone()
        self._keep_episodes = False  # only the first reset after restore keeps them
        obs = self.core.reset(mask)
        zeros = torch.zeros(self.batch_size + (1,), dtype=torch.float32)
        flags = torch.zeros(self.batch_size + (1,), dtype=torch.bool)
        logged = {t: zeros.clone() for t in LOGGED}
        logged["episode_return"] = self.core.episode_return[:, None].to(torch.float32)
        return TensorDict(
            {"observation": obs[:, None], **logged, "done": flags, "terminated": flags.clone(),
             "truncated": flags.clone()},
            batch_size=self.batch_size, device=self.device,
        )  # fmt: skip

    def restore(self, snapshot: dict[str, torch.Tensor]) -> None:
        """Carry on the episodes of ``snapshot`` (``DeployerCore.snapshot``): the next full reset
        keeps them (module docstring)."""
        self.core.restore(snapshot)
        self._keep_episodes = True

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        r = self.core.step(tensordict.get("action"))
        if self.step_counter is not None:
            self.step_counter += self.batch_size[0]
        column = dict(dtype=torch.float32, device=self.device)
        return TensorDict(
            {
                "observation": r.observation[:, None].to(**column),
                "reward": r.reward[:, None].to(**column),
                **{t: getattr(r, t)[:, None].to(**column) for t in LOGGED},
                "done": (r.terminated | r.truncated)[:, None].to(self.device),
                "terminated": r.terminated[:, None].to(self.device),
                "truncated": r.truncated[:, None].to(self.device),
            },
            batch_size=self.batch_size, device=self.device,
        )  # fmt: skip

    def _set_seed(self, seed: int | None) -> None:
        self.core.seed(0 if seed is None else int(seed))
