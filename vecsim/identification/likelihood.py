"""Multiple-model identification: which configuration's simulated response explains the telemetry.

For each candidate configuration the commanded sequence is simulated without noise from the
measured initial rate, and so is one spacecraft per error source moved by its 1-sigma from the
manifest: each thruster's output, each wheel's voltage, each rod's dipole, each axis of the
disturbance torque, and each axis of the initial rate (the measured first sample is off by the
gyro bias and one sample of white noise). Those error columns are simulated once, from rest, for
every recording whose initial rate turns the body by under ``SHARED_TURN`` over the sequence:
they change with the start by a relative ``|omega0| T`` (0.1-0.5% at the shipped manifests' 1e-4
rad/s), below the 1-sigma linearisation's own error, and it makes a batch of R recordings cost
about R + P simulations instead of R (1 + P). Both measured and simulated rates are taken
relative to their first sample, which cancels the gyro bias. To first order in the errors the
residual ``r = (w_m - w_m[0]) - (w_sim - w_sim[0])`` over samples 1..T-1 (3 (T - 1) numbers) is
then Gaussian,

    r ~ N(0, C),    C = sigma^2 I + D D^T,

with ``D`` the response changes of the error sources (3 (T - 1), P). Per axis, the first sample's
white noise enters every relative sample both as itself and through the initial rate the
simulation starts from, so one column holds both; the gyro bias moves the initial rate only. The
log-likelihood uses the Woodbury identity (P x P solves only). The most likely configuration is
the answer; "unknown" when even its ``r^T C^-1 r`` exceeds the chi-square quantile ``1 - alpha``
of 3 (T - 1) degrees of freedom.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from scipy.stats import chi2

from vecsim.inputs.manifest import Manifest
from vecsim.inputs.sequence import Sequence
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.hardware import bus_inertia_sigma, exact_spacecraft, plant_as_built
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import check_gyro_times, gyro_period_steps, run_sequence

SHARED_TURN = 0.01  # rad: below it a start shares the error columns simulated from rest
ERROR_SOURCES = (  # realisation field, manifest sigma (noise.<name>), nominal value
    ("thruster_scale", "thruster_scale_sigma"),
    ("wheel_voltage_scale", "wheel_voltage_sigma"),
    ("dipole_scale", "dipole_sigma"),
    ("disturbance_torque", "disturbance_torque_sigma"),
)


def perturbations(manifest: Manifest) -> list[tuple[str, int, float]]:
    """(realisation field, index, 1-sigma) of every error source with a sigma above zero, then the
    initial rate's three axes, moved by the gyro's white noise (or by its bias, without noise): the
    simulation starts from the measured first sample, off by one sample of noise and the bias."""
    out = []
    for field, sigma_name in ERROR_SOURCES:
        sigma = getattr(manifest.noise, sigma_name)
        width = {"thruster_scale": manifest.n_thrusters, "wheel_voltage_scale": manifest.n_wheels}.get(
            field, 3
        )
        out += [(field, i, sigma) for i in range(width) if sigma > 0]
    start = manifest.gyro.noise_sigma or manifest.gyro.bias_sigma
    return out + [("omega0", i, start) for i in range(3) if start > 0]


def hardware_moves(manifest: Manifest, uncertainty: float) -> list[tuple[str, tuple, float]]:
    """(``vecsim.physics.hardware.Spacecraft`` field, the entries it moves, 1-sigma) of every
    deviation of the manifest's ``[uncertainty]`` times ``uncertainty`` that moves the dynamics:
    each moment and product of the bus's inertia, each axis of its centre of mass, each thruster's
    tilt (and position, by position) and each wheel axis's tilt about the axes across it. A
    rotation about a couple's or a wheel's own axis moves nothing and is left out; the gyro's
    scale and misalignment move the reading, not the dynamics (``residual_model``)."""
    if uncertainty == 0.0:
        return []
    known, bus, k = manifest.uncertainty, bus_inertia_sigma(manifest), uncertainty
    out = [("bus_inertia_error", ((i, i),), k * bus[i, i]) for i in range(3)]
    out += [("bus_inertia_error", ((i, j), (j, i)), k * bus[i, j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    out += [("bus_com_offset", ((i,),), k * known.bus_com_sigma) for i in range(3)]
    thr = manifest.thrusters
    directions = thr.torque.T if thr.torque is not None else thr.forces  # (N, 3): what a tilt turns
    tilts = (("thruster_rotation", directions, known.thruster_tilt_sigma),
             ("wheel_rotation", manifest.wheels.axes, known.wheel_axis_sigma))  # fmt: skip
    for field, vectors, sigma in tilts:
        for n, vector in enumerate(vectors):
            unit = vector / np.linalg.norm(vector)
            out += [(field, ((n, i),), k * sigma) for i in range(3) if abs(unit[i]) < 1.0 - 1e-12]
    if thr.torque is None:
        sigma = k * known.thruster_position_sigma
        out += [("thruster_position_offset", ((n, i),), sigma) for n in range(thr.count) for i in range(3)]
    return [move for move in out if move[2] > 0]


def simulated_responses(
    manifest: Manifest, actions: torch.Tensor, durations, configurations, omega0: torch.Tensor,
    min_on_smoothing: float = 0.0, uncertainty: float = 0.0, perturbed: bool = True,
):  # fmt: skip
    """Body rates (R, C, 1 + P, T, 3) rad/s relative to the first sample: for each of R initial rates
    omega0 (R, 3) and C configurations, the nominal response to ``actions`` (S, A) over slots of
    ``durations`` (S,) s, then one per ``perturbations`` (the initial rate's last), with one per
    ``hardware_moves(manifest, uncertainty)`` before the initial rate's (``perturbed`` False: the
    nominal alone, P = 0); and the usage of the same spacecraft
    (``vecsim.physics.rollout.run_sequence``). Differentiable in ``actions``; ``min_on_smoothing``
    > 0 takes the thrusters' minimum on-time through its smooth surrogate (``agents.design``)."""
    moves, hardware = perturbations(manifest), hardware_moves(manifest, uncertainty)
    if not perturbed:
        moves, hardware = [], []
    R, C, V = len(omega0), len(configurations), 1 + len(moves) + len(hardware)
    shape = (R, C, V)
    nominal = draw_realisation(manifest, shape, None)
    fields = {f.name: getattr(nominal, f.name).clone() for f in dataclasses.fields(nominal)}
    fields["omega0"] = (
        torch.as_tensor(omega0, dtype=torch.float64)[:, None, None, :].expand(shape + (3,)).clone()
    )
    starts = [move for move in moves if move[0] == "omega0"]
    columns = [move for move in moves if move[0] != "omega0"]
    order = columns + [None] * len(hardware) + starts  # the initial rate's last (residual_model)
    for v, move in enumerate(order, start=1):
        if move is not None:
            field, index, sigma = move
            fields[field][:, :, v, index] += sigma
    realisation = dataclasses.replace(nominal, **fields)
    if hardware:
        craft = exact_spacecraft(manifest, shape, realisation)
        for v, (field, entries, sigma) in enumerate(hardware, start=1 + len(columns)):
            for entry in entries:
                getattr(craft, field)[(slice(None), slice(None), v, *entry)] += sigma
        plant = plant_as_built(manifest, configurations, craft, realisation, axis=1)
    else:
        plant = Plant.of_configurations(manifest, configurations, realisation, shape, axis=1)
    plant = dataclasses.replace(plant, min_on_smoothing=min_on_smoothing)
    state = initial_state(plant, realisation.omega0)
    actions = torch.as_tensor(actions, dtype=torch.float64)
    _, _, samples, usage = run_sequence(plant, state, actions, durations, gyro_period_steps(manifest))
    return samples.omega - samples.omega[..., :1, :], usage


def residual_model(
    manifest: Manifest, responses: torch.Tensor, uncertainty: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """From ``simulated_responses``' rates (..., 1 + P, T, 3): the nominal response over samples
    1..T-1 (..., L), L = 3 (T - 1), and the factor D (..., L, P') of its error covariance: a
    measured response r ~ N(nominal, sigma^2 I + D D^T) to first order, sigma^2 the third value.
    ``uncertainty`` (as given to ``simulated_responses``) adds the gyro's scale and misalignment:
    a reading (E + G) w moves by G_ij times the nominal response's axis j, on axis i. (Their error
    in the measured first sample, G w_0, also moves the rate the simulation starts from; at the
    shipped manifests' 1e-4 rad/s initial rates and 1e-4 errors that is 1e-8 rad/s, and is left
    out.)"""
    responses = responses[..., 1:, :]
    nominal = responses[..., 0, :, :].flatten(-2)
    D = (responses[..., 1:, :, :] - responses[..., :1, :, :]).flatten(-2).transpose(-1, -2)
    known = manifest.uncertainty
    reading = [(i, j, uncertainty * (known.gyro_scale_sigma if i == j else known.gyro_misalignment_sigma))
               for i in range(3) for j in range(3)]  # fmt: skip
    reading = [(i, j, s) for i, j, s in reading if s > 0]
    if reading:  # before the initial rate's columns, which stay last
        rates = responses[..., 0, :, :]  # (..., T - 1, 3)
        gyro = torch.zeros(rates.shape + (len(reading),), dtype=rates.dtype, device=rates.device)
        for c, (i, j, s) in enumerate(reading):
            gyro[..., i, c] = s * rates[..., j]
        start = -3 if any(move[0] == "omega0" for move in perturbations(manifest)) else D.shape[-1]
        D = torch.cat([D[..., :start], gyro.flatten(-3, -2), D[..., start:]], -1)
    sigma, bias = manifest.gyro.noise_sigma, manifest.gyro.bias_sigma
    dims = nominal.shape[-1]
    if sigma > 0:
        # the first sample's noise n0 enters every relative sample twice, as -n0 and through the
        # initial rate the simulation starts from (the omega0 columns, moved by sigma): one column
        # per axis holds both; the bias moves the initial rate only, in columns of its own
        first = torch.eye(3, dtype=torch.float64).repeat(dims // 3, 1) * sigma
        start = D[..., -3:]
        D = torch.cat([D[..., :-3], start + first, start * (bias / sigma)], -1)
    return nominal, D, max(sigma, 1e-12) ** 2  # a perfect gyro: the error sources alone


def whitened(residual: torch.Tensor, D: torch.Tensor, noise: float) -> tuple[torch.Tensor, torch.Tensor]:
    """r^T C^-1 r and log det C of residuals (..., L) under C = noise I + D D^T (D (..., L, P),
    broadcast against the residuals), by the Woodbury identity: P x P solves only."""
    small = torch.eye(D.shape[-1], dtype=torch.float64) + D.transpose(-1, -2) @ D / noise  # (..., P, P)
    projected = D.transpose(-1, -2) @ residual[..., None]  # (..., P, 1)
    quad = (residual**2).sum(-1) / noise - (projected * torch.linalg.solve(small, projected)).sum(
        (-1, -2)
    ) / noise**2
    logdet = residual.shape[-1] * math.log(noise) + torch.linalg.slogdet(small)[1]
    return quad, logdet


def residuals(
    manifest: Manifest, sequence: Sequence, t: np.ndarray, rates: np.ndarray, configurations: list,
    uncertainty: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor, float, torch.Tensor]:  # fmt: skip
    """Of telemetry series (rates (R, T, 3) rad/s at the manifest's gyro rate, t (T,) s from 0)
    against C ``configurations``: the residuals (R, C, L) from each candidate's nominal response
    from the series' own start, the factor D (1 or R, C, L, P) and noise of their covariance
    (``residual_model``), and the responses from rest (1, C, 1 + P, T, 3) its columns came from."""
    check_gyro_times(t, 1.0 / manifest.gyro.rate_hz)
    rates = torch.as_tensor(rates, dtype=torch.float64)
    starts = rates[:, 0]
    with torch.no_grad():
        own, _ = simulated_responses(
            manifest, sequence.actions, sequence.durations, configurations, starts, perturbed=False
        )  # (R, C, 1, T', 3): each from its own start
        if own.shape[-2] != rates.shape[-2]:
            raise ValueError(
                f"the sequence gives {own.shape[-2]} gyro samples at {manifest.gyro.rate_hz:g} Hz, the "
                f"telemetry {rates.shape[-2]}: not the telemetry of this sequence"
            )
        # the error columns from rest serve every start that turns the body by under SHARED_TURN
        # over the sequence: they change with the start by a relative |omega0| T
        alone = starts.norm(dim=-1) * float(sequence.durations.sum()) > SHARED_TURN
        rest = torch.zeros((1, 3), dtype=torch.float64)
        columns = [simulated_responses(manifest, sequence.actions, sequence.durations, configurations,
                                       start, uncertainty=uncertainty)[0]
                   for start in (rest, starts[alone]) if len(start)]  # fmt: skip
    _, D, noise = residual_model(manifest, columns[0], uncertainty)  # (1, C, L, P), shared by the batch
    if alone.any():
        D = D.expand(len(rates), *D.shape[1:]).clone()  # (R, C, L, P)
        D[alone] = residual_model(manifest, columns[-1], uncertainty)[1]
    measured = (rates - rates[:, :1])[:, None, 1:].flatten(-2)  # (R, 1, L): sample 0 is relative to itself
    return measured - own[..., 0, 1:, :].flatten(-2), D, noise, columns[0]


def ranked(names: list[str], loglik: torch.Tensor, known: torch.Tensor, distances: torch.Tensor, threshold):
    """One result per series: the most likely of ``names`` by ``loglik`` (R, C), "unknown" where
    ``known`` (R,) is False, with every candidate's ``distances`` (R, C) and log-likelihood."""
    results = []
    for r in range(len(loglik)):
        best = int(torch.argmax(loglik[r]))
        order = sorted(loglik[r].tolist(), reverse=True)
        results.append({
            "configuration": names[best] if known[r] else "unknown", "known": bool(known[r]),
            "nearest": names[best], "margin": order[0] - order[1] if len(names) > 1 else None,
            "distances": {n: float(q) for n, q in zip(names, distances[r])}, "threshold": threshold,
            "log_likelihood": {n: float(v) for n, v in zip(names, loglik[r])},
        })  # fmt: skip
    return results


def classify_by_likelihood(
    manifest: Manifest, sequence: Sequence, t: np.ndarray, rates: np.ndarray, alpha: float = 1e-3,
    configurations=None, uncertainty: float = 0.0,
) -> list[dict]:  # fmt: skip
    """Per telemetry series (rates (R, T, 3) rad/s at the manifest's gyro rate, t (T,) s from 0):
    the most likely configuration, "unknown" when its chi-square statistic is beyond the quantile
    1 - ``alpha``, the statistic and log-likelihood of every candidate (default: every
    configuration of the manifest). ``uncertainty`` > 0 integrates out the manifest's
    ``[uncertainty]`` deviations times it too, linearised as the output errors are."""
    configurations = list(manifest.configurations if configurations is None else configurations)
    residual, D, noise, _ = residuals(manifest, sequence, t, rates, configurations, uncertainty)
    dims = residual.shape[-1]
    quad, logdet = whitened(residual, D, noise)
    loglik = -0.5 * (quad + logdet + dims * math.log(2 * math.pi))  # (R, C)
    threshold = float(chi2.ppf(1.0 - alpha, dims))
    best = loglik.argmax(-1, keepdim=True)
    return ranked([c.name for c in configurations], loglik, quad.gather(-1, best)[:, 0] <= threshold, quad,
                  threshold)  # fmt: skip
