"""The deployer environment's core: batched episodes of simulation, clustering and reward.

One environment holds every candidate configuration times ``realisations`` noisy spacecraft, all
driven by the same actuation. ``E`` environments advance in one tensor program: a step applies each
environment's action for one slot to its ``C x R`` spacecraft, appends the gyro response, clusters
the response so far (all environments in one batched soft-DTW k-means) and scores it (paper 2.7) by
Eq. 11 (``vecsim.episodes.reward``), its costs averaged over the environment's spacecraft. The
response the classifier sees: gyro rates averaged over each period of ``sample_hz`` (a boxcar, which
cuts white noise by the square root of the samples averaged), relative to the first averaged sample
(the unknown initial rate cancels), times ``rate_scale``.

Episode end (``labelling = "horizon"``, the default): ``terminated`` on success (F1 = 1), on any
body-rate component of any spacecraft above the rate limit (which also costs
``rate_limit_penalty``) and at the slot limit; never ``truncated``. With ``"gym"`` the slot limit
truncates instead; with ``"paper"`` the rate limit and the slot limit terminate and success
truncates (paper 3.1). ``reset(mask)`` restarts only the masked environments, each with fresh noise drawn
from its own generator, so environments never share random numbers and a seed replays a rollout.

The two expensive parts are passed in, so that a peer or a timer composes with the core instead
of overriding it: ``simulator`` (default ``BatchedSimulator``: the torch simulator of
``vecsim.physics.rollout``) advances every spacecraft by a slot, and ``clusterer`` (default: the one the
scenario's ``classifier.mode`` names, ``vecsim.episodes.labellers``) labels the responses.

Shapes: E environments, C configurations, R realisations, A = N + M + 3 action components
(``vecsim.inputs.action``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch

from vecsim.episodes.labellers import IncrementalClusterer, KMeansClusterer
from vecsim.episodes.reward import cost_normalisers, slot_reward
from vecsim.identification.preprocessing import boxcar_means, relative_series
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.limits import MAX_SPACECRAFT
from vecsim.inputs.manifest import Manifest, ManifestError, steps_in
from vecsim.inputs.scenario import Scenario, candidate_stages
from vecsim.physics.dynamics import Plant, State, initial_state
from vecsim.physics.noise import Realisation, draw_realisation, measure_rates
from vecsim.physics.rollout import gyro_period_steps, run_slot
from vecsim.softdtw.f1 import f1_best_permutation


class StepResult(NamedTuple):
    """Per environment (E,): observation (slots taken), reward and its terms, episode flags."""

    observation: torch.Tensor
    reward: torch.Tensor
    f1: torch.Tensor
    thruster_cost: torch.Tensor
    wheel_cost: torch.Tensor
    rate_exceeded: torch.Tensor
    success: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    episode_return: torch.Tensor  # the reward summed since the episode's reset, this step included


class BatchedSimulator:
    """The core's default simulator: every spacecraft of every environment in one torch program
    (``vecsim.physics.rollout.run_slot``); ``fused`` runs the compiled step."""

    def __init__(self, fused: bool = False):
        self.fused = fused

    def reset(self, plant: Plant, envs: list[int]) -> None:
        """Environments ``envs`` start new episodes on ``plant`` (nothing to do: the state is the core's)."""

    def run_slot(self, plant: Plant, state: State, action: torch.Tensor, n_steps: int, sample_every: int):
        """Hold ``action`` (E, A) for ``n_steps`` steps on every spacecraft (E, C, R). Returns the
        new state, the true rates at the gyro samples (E, C, R, n, 3) rad/s, the thruster on-time
        (E, C, R, N) s and the wheel energy (E, C, R, M) J."""
        with torch.no_grad():  # as under a collector: one compiled graph, not one per grad mode
            state, samples, usage = run_slot(
                plant, state, action[:, None, None, :], n_steps, sample_every, self.fused
            )
        return state, samples.omega, usage.thruster_on_time, usage.wheel_energy


class DeployerCore:
    """Batched episodes of ``num_envs`` deployer environments (see the module docstring).

    ``seed`` fixes every draw: environment e uses generators seeded from (seed, first_env + e), so
    a batch split over processes (``first_env`` of each part) draws what the whole batch would. The
    simulation runs on ``device`` in float64; clustering runs on the CPU. ``simulator`` and
    ``clusterer``: see the module docstring.
    """

    def __init__(
        self,
        manifest: Manifest,
        scenario: Scenario,
        num_envs: int,
        seed: int = 0,
        device="cpu",
        first_env: int = 0,
        simulator=None,
        clusterer=None,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if first_env < 0:
            raise ValueError(f"first_env must be >= 0, got {first_env}")
        self.manifest, self.scenario, self.num_envs = manifest, scenario, num_envs
        self.device = torch.device(device)
        stages = candidate_stages(scenario, manifest)
        for stage in stages:
            if not 0 <= stage < len(manifest.configurations):
                raise ManifestError(
                    f"{scenario.source}: episode.stages names stage {stage}, but {manifest.source} has "
                    f"stages 0..{len(manifest.configurations) - 1}"
                )
        if len(set(stages)) != len(stages) or len(stages) < 2:
            raise ValueError(f"episode.stages must name at least 2 distinct stages, got {list(stages)}")
        self.stages = tuple(stages)
        self.configurations = [manifest.configurations[s] for s in stages]
        sim, clf = manifest.simulation, scenario.classifier
        self.n_configs, self.n_real = len(stages), clf.realisations
        spacecraft = num_envs * self.n_configs * self.n_real
        if spacecraft > MAX_SPACECRAFT:
            raise ValueError(
                f"{num_envs} environments x {self.n_configs} configurations x {self.n_real} realisations are "
                f"{spacecraft:,} spacecraft; at most {MAX_SPACECRAFT:,} fit in memory here"
            )
        self.slot_steps = steps_in(sim.slot_duration, sim.dt)
        self.gyro_every = gyro_period_steps(manifest)
        gyro_per_slot = self.slot_steps // self.gyro_every
        average = steps_in(1.0 / clf.sample_hz, 1.0 / manifest.gyro.rate_hz)
        if average is None or gyro_per_slot % average:
            raise ValueError(
                f"classifier.sample_hz {clf.sample_hz} must divide the gyro rate {manifest.gyro.rate_hz} Hz "
                f"and give whole samples per {sim.slot_duration} s slot"
            )
        self.average, self.samples_per_slot = average, gyro_per_slot // average
        self.max_slots = sim.max_slots
        self.layout = ActionLayout.of(manifest)
        self.low, self.high = self.layout.bounds(device=self.device)
        # the true configuration (C * R,) of each series of an environment
        self.truth = np.repeat(np.arange(self.n_configs), self.n_real)
        self.thruster_norm, self.wheel_norm = cost_normalisers(manifest)  # s, J (Eq. 11)
        # the fused (compiled) step on the CPU; on CUDA the eager step, as torch.compile there needs triton
        self.simulator = BatchedSimulator(fused=self.device.type == "cpu") if simulator is None else simulator
        if clusterer is None:
            clusterer = (IncrementalClusterer if clf.mode == "incremental" else KMeansClusterer)(clf)
        self.clusterer = clusterer
        self.first_env = int(first_env)
        self.max_length = self.max_slots * self.samples_per_slot  # averaged samples in a full episode
        self.seed(seed)
        self._no_episodes()

    # ------------------------------------------------------------------ seeding and reset
    def seed(self, seed: int) -> None:
        """Re-seed every environment's random streams (noise and k-means); running episodes go on
        with the new streams, and the next reset of environment e draws from them."""
        self._seed = int(seed)
        ids = range(self.first_env, self.first_env + self.num_envs)
        self._generators = [torch.Generator().manual_seed(self._seed * 100_003 + e) for e in ids]
        self._kmeans_streams = [np.random.RandomState([self._seed, e]) for e in ids]

    def _no_episodes(self) -> None:
        """Placeholder state of the right shapes; every environment must be reset before a step."""
        shape = (self.num_envs, self.n_configs, self.n_real)
        self.realisation = draw_realisation(self.manifest, shape, None, device=self.device)
        self.plant = Plant.of_configurations(
            self.manifest, self.configurations, self.realisation, shape, axis=1, device=self.device
        )
        self.state = initial_state(self.plant, torch.zeros(3, dtype=torch.float64))
        self.response = torch.zeros(*shape, self.max_length, 3, dtype=torch.float64)  # averaged, rad/s, CPU
        self.slot = torch.zeros(self.num_envs, dtype=torch.long)
        self.episode_return = torch.zeros(self.num_envs, dtype=torch.float64)
        self.needs_reset = torch.ones(self.num_envs, dtype=torch.bool)

    # ------------------------------------------------------------------ in-flight episodes
    def snapshot(self) -> dict[str, torch.Tensor]:
        """What the running episodes and the random streams hold, as CPU tensors of fixed shapes
        with the environments first (E, ...): ``restore`` carries the episodes on exactly (a
        checkpoint between rollouts, a collector worker's mirror). Tensors may be the live ones."""
        out = {f"realisation.{n}": getattr(self.realisation, n) for n in Realisation.__dataclass_fields__}
        out.update({f"state.{n}": getattr(self.state, n) for n in State._fields})
        out.update(response=self.response, slot=self.slot, episode_return=self.episode_return,
                   needs_reset=self.needs_reset)  # fmt: skip
        shape = (self.num_envs, self.n_configs * self.n_real, self.n_configs, self.max_length, 3)
        out.update({f"clusterer.{k}": v for k, v in self.clusterer.carried(shape).items()})
        out["noise_rng"] = torch.stack([g.get_state() for g in self._generators])
        kmeans = [rs.get_state() for rs in self._kmeans_streams]  # (name, keys, pos, has_gauss, cached)
        out["kmeans_keys"] = torch.as_tensor(np.stack([k[1] for k in kmeans]).astype(np.int64))
        out["kmeans_pos"] = torch.tensor([k[2] for k in kmeans], dtype=torch.long)
        out["kmeans_has_gauss"] = torch.tensor([k[3] for k in kmeans], dtype=torch.long)
        out["kmeans_cached"] = torch.tensor([k[4] for k in kmeans], dtype=torch.float64)
        return {k: v.detach().cpu() for k, v in out.items()}

    def restore(self, snapshot: dict[str, torch.Tensor]) -> None:
        """Carry on the episodes and streams of ``snapshot`` (what ``snapshot`` returned, for the same
        manifest, scenario and number of environments); ValueError names what does not fit."""
        mine = self.snapshot()
        if set(snapshot) != set(mine):
            raise ValueError(f"episode state has entries {sorted(snapshot)}, expected {sorted(mine)}")
        for name, value in snapshot.items():
            if tuple(value.shape) != tuple(mine[name].shape) or value.dtype != mine[name].dtype:
                raise ValueError(
                    f"episode state {name}: {value.dtype} {tuple(value.shape)}, expected "
                    f"{mine[name].dtype} {tuple(mine[name].shape)}"
                )
        snapshot = {k: v.clone() for k, v in snapshot.items()}  # never alias the caller's tensors
        on = dict(device=self.device)
        self.realisation = Realisation(
            **{n: snapshot[f"realisation.{n}"].to(**on) for n in Realisation.__dataclass_fields__}
        )
        self.plant = dataclasses.replace(self.plant, realisation=self.realisation)
        self.state = State(*(snapshot[f"state.{n}"].to(**on) for n in State._fields))
        self.response, self.slot = snapshot["response"], snapshot["slot"]
        self.episode_return, self.needs_reset = snapshot["episode_return"], snapshot["needs_reset"]
        self.clusterer.carry(
            {k.split(".", 1)[1]: v for k, v in snapshot.items() if k.startswith("clusterer.")}
        )
        for g, state in zip(self._generators, snapshot["noise_rng"]):
            g.set_state(state.clone())  # a row of its own: set_state crashes on a view at an offset
        for e, rs in enumerate(self._kmeans_streams):
            keys = snapshot["kmeans_keys"][e].numpy().astype(np.uint32)
            pos, gauss = int(snapshot["kmeans_pos"][e]), int(snapshot["kmeans_has_gauss"][e])
            rs.set_state(("MT19937", keys, pos, gauss, float(snapshot["kmeans_cached"][e])))

    def reset(self, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Start new episodes in the environments of ``mask`` (E,) bool (all when None); returns
        the observation (E,) of every environment."""
        mask = (
            torch.ones(self.num_envs, dtype=torch.bool)
            if mask is None
            else torch.as_tensor(mask).reshape(-1).cpu()
        )
        envs = torch.nonzero(mask).reshape(-1).tolist()
        if envs:
            fresh = [
                draw_realisation(
                    self.manifest, (self.n_configs, self.n_real), self._generators[e], device=self.device
                )
                for e in envs
            ]
            index = torch.as_tensor(envs, device=self.device)
            self.realisation = Realisation(**{
                name: getattr(self.realisation, name).index_put(
                    (index,), torch.stack([getattr(f, name) for f in fresh])
                )
                for name in Realisation.__dataclass_fields__
            })  # fmt: skip
            self.plant = dataclasses.replace(self.plant, realisation=self.realisation)
            start = initial_state(self.plant, self.realisation.omega0)
            self.state = State(
                *(torch.where(self._env_mask(index, s), n, s) for s, n in zip(self.state, start))
            )
            self.slot[mask] = 0
            self.episode_return[mask] = 0.0
            self.response[mask] = 0.0
            self.needs_reset[mask] = False
            self.simulator.reset(self.plant, envs)
            self.clusterer.reset(envs)
        return self.observation()

    def _env_mask(self, index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[index] = True
        return mask.reshape(-1, *([1] * (like.ndim - 1)))

    def observation(self) -> torch.Tensor:
        """Slots taken (E,), float32: the agent's whole observation (paper 3.1)."""
        return self.slot.to(torch.float32)

    # ------------------------------------------------------------------ one slot
    def step(self, action: torch.Tensor) -> StepResult:
        """Apply ``action`` (E, A) for one slot in every environment (clipped to the bounds)."""
        action = torch.as_tensor(action, dtype=torch.float64, device=self.device).detach()
        if action.shape != (self.num_envs, self.layout.size):
            raise ValueError(
                f"action must have shape ({self.num_envs}, {self.layout.size}), got {tuple(action.shape)}"
            )
        if not torch.isfinite(action).all():
            raise ValueError("action contains NaN or infinite values")
        if self.needs_reset.any():
            raise RuntimeError(
                f"environments {torch.nonzero(self.needs_reset).reshape(-1).tolist()} ended: reset them first"
            )
        omega, on_time, energy = self.advance(action)
        f1 = torch.as_tensor(self.classify(), dtype=torch.float64)

        rew = self.scenario.reward
        thruster_cost = (on_time.sum(-1).mean((1, 2)) / self.thruster_norm).cpu()
        wheel_cost = (energy.abs().sum(-1).mean((1, 2)) / self.wheel_norm).cpu()
        rate_exceeded = (omega.abs().amax((1, 2, 3, 4)) > self.manifest.simulation.rate_limit).cpu()
        success = f1 >= 1.0 - 1e-12
        reward = slot_reward(rew, thruster_cost, wheel_cost, f1, rate_exceeded)
        at_limit = self.slot >= self.max_slots
        labelling = self.scenario.episode.labelling
        if labelling == "horizon":
            terminated, truncated = rate_exceeded | success | at_limit, torch.zeros_like(success)
        elif labelling == "paper":
            terminated, truncated = rate_exceeded | at_limit, success & ~(rate_exceeded | at_limit)
        else:
            terminated, truncated = rate_exceeded | success, at_limit & ~(rate_exceeded | success)
        self.needs_reset |= terminated | truncated
        self.episode_return += reward
        return StepResult(
            self.observation(), reward, f1, thruster_cost, wheel_cost, rate_exceeded, success, terminated,
            truncated, self.episode_return.clone(),
        )  # fmt: skip

    def advance(self, action: torch.Tensor):
        """Simulate one slot of ``action`` (E, A) (clipped), append the gyro response, count the
        slot; no clustering. Returns the true rates at the gyro samples (E, C, R, n, 3), thruster
        on-time (E, C, R, N) s and wheel energy (E, C, R, M) J."""
        action = torch.as_tensor(action, dtype=torch.float64, device=self.device).detach()
        action = action.clamp(self.low, self.high)
        self.state, omega, on_time, energy = self.simulator.run_slot(
            self.plant, self.state, action, self.slot_steps, self.gyro_every
        )
        averaged = boxcar_means(self._measure(omega), self.average).cpu()
        first = self.slot * self.samples_per_slot
        for e in range(self.num_envs):  # environments may be at different slots after partial resets
            self.response[e, :, :, first[e] : first[e] + self.samples_per_slot] = averaged[e]
        self.slot += 1
        return omega, on_time, energy

    def _measure(self, omega: torch.Tensor) -> torch.Tensor:
        """Gyro samples (E, C, R, n, 3): true rates plus bias plus white noise, each environment
        from its own generator."""
        sigma = self.manifest.gyro.noise_sigma
        bias = self.realisation.gyro_bias
        return torch.stack(
            [measure_rates(omega[e], bias[e], sigma, self._generators[e]) for e in range(self.num_envs)]
        )

    def series(self, e: int | None = None):
        """The classifier's input so far (``vecsim.identification.preprocessing``): a list of E tensors
        (C * R, T, 3), or the tensor of environment e."""
        envs = range(self.num_envs) if e is None else [e]
        out = []
        for k in envs:
            length = int(self.slot[k]) * self.samples_per_slot
            x = relative_series(self.response[k, :, :, :length], self.scenario.classifier.rate_scale)
            out.append(x.reshape(self.n_configs * self.n_real, length, 3))
        return out[0] if e is not None else out

    def classify(self) -> np.ndarray:
        """F1 (E,) of the clusterer's labels of each environment's response so far against the
        true configurations; environments with the same series length are clustered together."""
        f1 = np.zeros(self.num_envs)
        series = self.series()
        for length in sorted(set(int(s) for s in self.slot)):
            group = [e for e in range(self.num_envs) if int(self.slot[e]) == length]
            labels = self.clusterer.labels(
                torch.stack([series[e] for e in group]), group, self.n_configs,
                [self._kmeans_streams[e] for e in group],
            )  # fmt: skip
            truth = np.broadcast_to(self.truth, labels.shape)
            f1[group] = f1_best_permutation(labels, truth, n_classes=self.n_configs)[0]
        return f1
