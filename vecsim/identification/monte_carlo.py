"""The Bayes limit by Monte Carlo: the configurations' evidence with the hardware integrated out by
drawing it, not by linearising in it.

``marginal`` and ``limit`` (``vecsim.identification.likelihood``) take the response to first order
in every deviation of the manifest's ``[uncertainty]``. Here the hardware is drawn instead:
``draws`` spacecraft from the section's priors times ``uncertainty``
(``vecsim.physics.hardware.draw_spacecraft``, their output errors left nominal), each simulated
from rest through every candidate configuration with the batched simulator, the gyro's reading
errors applied. A draw n moves configuration c's response by ``shift[n, c]`` (its response less
the exact hardware's), and the evidence is the mean over the draws of the Gaussian likelihood
that keeps the output errors and the gyro noise linear:

    p(y | c) ~ (1/N) sum_n N(y - mu_c - shift[n, c]; 0, sigma^2 I + D_c D_c^T),

with ``mu_c`` the nominal response from the recording's own start and ``D_c`` the output-error
columns (``residuals``). The shifts are simulated from rest (they change with the start by a
relative ``|omega0| T``, as the columns do), once for every recording, and the draws are shared
by the configurations (common random numbers). Where the shifts are small against the noise,
this and the linearised evidence agree; where they are not, this is the one that holds. Its
effective sample size per recording and configuration, ``(sum w)^2 / sum w^2``, says how well the
draws cover it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from vecsim.identification.likelihood import ranked, residuals, simulated_responses
from vecsim.inputs.manifest import Manifest
from vecsim.inputs.sequence import Sequence
from vecsim.physics.dynamics import initial_state
from vecsim.physics.hardware import draw_spacecraft, gyro_reading, plant_as_built
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import gyro_period_steps, run_sequence

DRAWS = 2000  # spacecraft per configuration: a few seconds of the batched simulator on deployer6
SEED = 2**30 + 3  # the draws' seed, apart from any command's recordings and hardware


@torch.no_grad()
def hardware_shifts(
    manifest: Manifest, sequence: Sequence, configurations: list, uncertainty: float, draws: int = DRAWS,
    seed: int = SEED,
) -> torch.Tensor:  # fmt: skip
    """(N, C, L): how ``draws`` spacecraft drawn with the ``[uncertainty]`` deviations times
    ``uncertainty`` (output errors nominal) move each configuration's response from rest, relative
    to its first sample over samples 1..T-1, from the exact hardware's."""
    rest = torch.zeros((1, 3), dtype=torch.float64)
    exact, _ = simulated_responses(
        manifest, sequence.actions, sequence.durations, configurations, rest, perturbed=False
    )  # (1, C, 1, T, 3)
    craft = draw_spacecraft(manifest, draws, seed, uncertainty)
    shape = (draws, len(configurations))
    nominal = draw_realisation(manifest, shape, None)
    outputs = {"thruster_scale", "wheel_voltage_scale", "dipole_scale"}  # linear in D: left nominal
    fields = {}
    for f in dataclasses.fields(craft):  # one spacecraft through every configuration
        value = getattr(craft, f.name)
        fields[f.name] = (
            getattr(nominal, f.name) if f.name in outputs else value[:, None].expand(shape + value.shape[1:])
        )
    craft = dataclasses.replace(craft, **fields)
    plant = plant_as_built(manifest, configurations, craft, nominal, axis=1)
    state = initial_state(plant, torch.zeros(shape + (3,), dtype=torch.float64))
    actions = torch.as_tensor(sequence.actions, dtype=torch.float64)
    _, _, samples, _ = run_sequence(plant, state, actions, sequence.durations, gyro_period_steps(manifest))
    read = gyro_reading(samples.omega, craft)
    read = read - read[..., :1, :]
    return (read - exact[0, :, 0])[..., 1:, :].flatten(-2)


def whitening(D: torch.Tensor, shifts: torch.Tensor, noise: float) -> tuple:
    """For the covariance noise I + D D^T (D (C, L, P)): the Cholesky factor (C, P, P) of
    I + D^T D / noise, log det of the covariance (C,), the ``shifts`` (N, C, L) projected on the
    columns (C, P, N), and D."""
    small = torch.eye(D.shape[-1], dtype=torch.float64) + D.transpose(-1, -2) @ D / noise
    factor = torch.linalg.cholesky(small)
    logdet = D.shape[-2] * math.log(noise) + 2 * factor.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    return factor, logdet, torch.einsum("clp,ncl->cpn", D, shifts), D


def classify_by_monte_carlo(
    manifest: Manifest, sequence: Sequence, t: np.ndarray, rates: np.ndarray, configurations: list,
    shifts: torch.Tensor,
) -> list[dict]:  # fmt: skip
    """Per telemetry series (rates (R, T, 3) rad/s at the manifest's gyro rate, t (T,) s from 0):
    the configuration of the largest Monte Carlo evidence (module docstring) over the hardware
    draws' ``shifts`` (``hardware_shifts`` of the same ``configurations``), with every
    candidate's log-evidence (``log_likelihood``, and its negative as ``distances``) and the
    draws' effective sample size (``effective_draws``). No open set: the limit of the nearest
    configuration's accuracy."""
    draws = len(shifts)
    with torch.no_grad():
        residual, D, noise, _ = residuals(manifest, sequence, t, rates, configurations)  # (R, C, L)
        shift_sq = (shifts**2).sum(-1).T  # (C, N)
        dims = residual.shape[-1]
        evidence, ess, covariance = [], [], None
        for r, res in enumerate(residual):  # (C, L): one recording at a time keeps (C, P, N) the largest
            if covariance is None or D.shape[0] > 1:  # the columns from rest, or the recording's own
                covariance = whitening(D[r if D.shape[0] > 1 else 0], shifts, noise)
            factor, logdet, projected_shifts, columns = covariance
            error_sq = (res**2).sum(-1)[:, None] - 2 * torch.einsum("cl,ncl->cn", res, shifts) + shift_sq
            projected = columns.transpose(-1, -2) @ res[..., None] - projected_shifts  # (C, P, N)
            solved = torch.linalg.solve_triangular(factor, projected, upper=False)
            quad = error_sq / noise - (solved**2).sum(-2) / noise**2  # (C, N)
            log_p = -0.5 * (quad + logdet[:, None] + dims * math.log(2 * math.pi))
            evidence.append(torch.logsumexp(log_p, -1) - math.log(draws))
            ess.append(1.0 / (torch.softmax(log_p, -1) ** 2).sum(-1))
    evidence, ess = torch.stack(evidence), torch.stack(ess)
    names = [c.name for c in configurations]
    results = ranked(names, evidence, torch.ones(len(evidence), dtype=bool), -evidence, None)
    for result, row in zip(results, ess.tolist()):
        result["effective_draws"] = dict(zip(names, row))
    return results
