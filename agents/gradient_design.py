"""Gradient design of an actuation sequence through the differentiable simulator: the objective
and its optimiser (``agents.design`` is the command). The actions (K, A) are kept within their
bounds by ``a = low + (high - low) sigmoid(u)`` (``bounded``; with a budget, the thruster duties
then scaled down together, ``within_budget``), and ``u`` is raised by Adam (``optimise``) on

    J = smooth-min over configuration pairs (i, j) of log( D(m_i, m_j) / (s_i + s_j) )
        - sum over slots of (a1 C_GT + a2 C_RW)

with the responses of every configuration to the sequence simulated for ``realisations`` noisy
spacecraft each (the same draws at every iteration) and preprocessed as the classifier sees them
(``vecsim.identification.preprocessing``): ``m_i`` the mean response of configuration i, ``s_i`` the
mean soft-DTW divergence of its realisations from ``m_i``, ``D`` the soft-DTW divergence
(``vecsim.softdtw.metric``, exact gradients), the cost terms those of the scenario's Eq. 11. With
``distance="euclidean"``, ``D`` and ``s_i`` use the time-aligned squared distance instead: the
separation, relative to the spread, that a likelihood on the gyro rates weighs (``eval.identify
--method likelihood``), where soft-DTW forgives shifts in time. With ``distance="likelihood"``, the
ratio of pair (i, j) is the chi-square distance that the multiple-model likelihood
(``vecsim.identification.likelihood``) sees between them: the mean of ``(n_i - n_j)^T C_j^-1 (n_i -
n_j)`` and its mirror, ``n_i`` the noise-free response of configuration i and ``C_j = sigma^2 I +
D_j D_j^T`` the covariance of j's measured response, from the gyro noise and each actuator error
source at its manifest 1-sigma (first order), so that a difference the thruster errors could also
make counts for little; with ``uncertainty``, also from the hardware deviations of the manifest's
``[uncertainty]`` times it (``vecsim.identification.likelihood.hardware_moves``), so that the
sequence separates the configurations whatever the hardware.

Switches: the thrusters' minimum on-time is a jump, so the gradient is taken through its smooth
surrogate (``vecsim.physics.actuators.pwm_on_time`` with ``smoothing``: a duty below the threshold is led
up to it); the PWM edges make the torque piecewise linear in the duty, and autograd takes their
one-sided slopes.
"""

from __future__ import annotations

import dataclasses

import torch

from vecsim.episodes.reward import cost_normalisers
from vecsim.identification.likelihood import residual_model, simulated_responses, whitened
from vecsim.identification.preprocessing import classifier_series
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.manifest import Manifest
from vecsim.inputs.scenario import Scenario, candidate_stages
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.hardware import check_uncertainty
from vecsim.physics.noise import draw_realisation, measure_rates
from vecsim.physics.rollout import gyro_period_steps, run_sequence
from vecsim.softdtw.metric import cdist_soft_dtw_normalized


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
    uncertainty: float = 0.0  # likelihood: of the manifest's [uncertainty], integrated out too

    @classmethod
    def build(
        cls, manifest: Manifest, scenario: Scenario, realisations: int, seed: int, smoothing: float,
        distance: str = "softdtw", uncertainty: float = 0.0,
    ):  # fmt: skip
        stages = list(candidate_stages(scenario, manifest))
        configs = [manifest.configuration(s) for s in stages]
        shape = (len(configs), realisations)
        realisation = draw_realisation(manifest, shape, torch.Generator().manual_seed(seed))
        plant = dataclasses.replace(
            Plant.of_configurations(manifest, configs, realisation, shape, axis=0), min_on_smoothing=smoothing
        )
        check_uncertainty(manifest, uncertainty)
        if uncertainty and distance != "likelihood":
            raise ValueError(
                "--uncertainty enters the objective through the likelihood: give --distance likelihood"
            )
        return cls(
            manifest,
            scenario,
            plant,
            realisations,
            seed + 1,
            smoothing,
            tuple(configs),
            distance,
            uncertainty,
        )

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
            self.manifest,
            actions,
            durations,
            self.configurations,
            torch.zeros(1, 3),
            self.smoothing,
            self.uncertainty,
        )
        nominal, D, noise = residual_model(self.manifest, responses[0], self.uncertainty)  # (C, L), (C, L, P)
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
