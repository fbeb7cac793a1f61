"""Least-squares inertia estimation from gyro and wheel telemetry: classical identification.

Euler's equation in momentum form (``vecsim.physics.dynamics``): ``H = I w + h_w`` and ``dH/dt = M - w x H``,
with ``I`` the locked-wheel inertia about the centre of mass and ``h_w = J sum_m g_m Omega_m`` the
rotors' momentum relative to the body, from the wheel-speed telemetry. ``I v`` is linear in the six
inertia parameters ``p = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)``: ``I v = L(v) p``. Over each gyro sample
interval ``[t_i, t_i+1]``, exactly,

    I (w_i+1 - w_i) + int w x (I w) dt = int M dt - (h_i+1 - h_i) - int w x h_w dt

(the integrals by the trapezoid rule over the samples; the thruster impulse exactly, from the
commanded duties through the PWM and valve model). Differencing single samples would differentiate
the gyro noise, so the rows are the **filtered form**: the gyro samples are averaged over windows of
``window`` samples, and each row is the difference of two adjacent window means, which is a
hat-weighted sum of the interval equations above. Its noise, ``I (n_k+1 - n_k)`` with window-mean
noise ``n_k`` of variance ``sigma^2 / window`` per axis, is correlated between neighbouring rows;
the generalised least squares uses that covariance (with ``I`` the mean of the manifest's
configurations). The same noise sits in the regressors (errors in variables), which would shrink
the estimate; its expected contribution to the normal equations is taken off (bias-compensated
least squares), at most half of the information where the sequence excites an axis little, so
that a weak excitation (one slot) still leaves some shrinkage.

Unknowns beside ``p`` (flat prior): the constant disturbance torque (3, prior N(0, sigma_d^2)),
each thruster's output error (N, prior N(0, sigma_thr^2)), both from the manifest's [noise]. Where
the manifest gives thrusters by position and force, their torque (r - c) x F needs the centre of
mass c: each configuration is then tried with its own (``classify_telemetry``), so that the
centre-of-mass shift after a release is a cue too. (Estimating c with the inertia is linear as
well, but along the direction where a shift of c mimics a change of inertia, gyro noise in the
regressors biases the joint estimate by metres on ``deployer6-single``.) The magnetorquer torque
uses the commanded dipoles and the field in body axes along the attitude integrated from the gyro
(from the simulator's identity start). Not modelled: the gyro bias (constant, it cancels in the
differences and only enters the small gyroscopic terms) and the gyro noise inside those terms.

The estimate's covariance is the posterior covariance of the linear model, multiplied by the
residuals' reduced chi-square where the residuals say the noise is larger than modelled.
A configuration of the manifest is then the nearest in Mahalanobis distance, and "unknown" when
even the nearest is beyond the chi-square quantile ``1 - alpha`` (``classify_telemetry``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.stats import chi2

from vecsim.inputs.action import ActionLayout
from vecsim.inputs.manifest import Manifest, steps_in
from vecsim.inputs.sequence import Sequence
from vecsim.physics.actuators import pwm_on_time, valve_step
from vecsim.physics.dynamics import cross, rotate_to_body
from vecsim.physics.hardware import bus_inertia_sigma, exact_spacecraft, massprops_as_built
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import check_gyro_times

PARAMETERS = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")


def inertia_operator(v: torch.Tensor) -> torch.Tensor:
    """L(v) (*S, 3, 6) with I v = L(v) p for p = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) and v (*S, 3)."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    rows = ((x, o, o, y, z, o), (o, y, o, x, o, z), (o, o, z, o, x, y))
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


UNIT_OPERATORS = inertia_operator(torch.eye(3, dtype=torch.float64))  # (3, 3, 6): L(e_a)


def inertia_matrix(p: torch.Tensor) -> torch.Tensor:
    """The symmetric inertia (*S, 3, 3) of parameters p (*S, 6)."""
    xx, yy, zz, xy, xz, yz = p.unbind(-1)
    return torch.stack([torch.stack(r, -1) for r in ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))], -2)


def inertia_parameters(inertia) -> np.ndarray:
    """p (6,) of a (3, 3) inertia."""
    i = np.asarray(inertia, dtype=float)
    return np.array([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def skew(v: torch.Tensor) -> torch.Tensor:
    """[v]x (*S, 3, 3) with [v]x u = v x u."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([torch.stack(r, -1) for r in ((o, -z, y), (z, o, -x), (-y, x, o))], -2)


def thruster_openings(manifest: Manifest, sequence: Sequence, sample_steps: int) -> torch.Tensor:
    """Nominal valve openings integrated over each gyro sample interval (n, N) s: the commanded
    duties through the PWM and the first-order valve (``vecsim.physics.actuators``), as the simulator
    applies them, with the valve state carried from slot to slot."""
    thr, dt = manifest.thrusters, manifest.simulation.dt
    layout = ActionLayout.of(manifest)
    period = 1.0 / thr.pwm_frequency
    valve = torch.zeros(manifest.n_thrusters, dtype=torch.float64)
    per_step = []
    for action, duration in zip(sequence.actions, sequence.durations):
        duty, _, _ = layout.split(torch.as_tensor(action, dtype=torch.float64))
        on_time = pwm_on_time(duty, period, thr.min_on_time)
        for k in range(steps_in(float(duration), dt)):
            valve, mean = valve_step(valve, on_time, k * dt, dt, period, thr.valve_time_constant)
            per_step.append(mean * dt)
    return torch.stack(per_step).unflatten(0, (-1, sample_steps)).sum(1)


def slot_of_samples(sequence: Sequence, t: np.ndarray) -> np.ndarray:
    """The slot (n,) whose command holds over each sample interval [t_i, t_i+1]."""
    ends = np.cumsum(sequence.durations)
    middle = 0.5 * (t[1:] + t[:-1])
    return np.minimum(np.searchsorted(ends, middle), len(ends) - 1)


def gyro_attitude(omega: torch.Tensor, dt: float) -> torch.Tensor:
    """Quaternions (R, T, 4), scalar first, integrated from rates (R, T, 3) rad/s sampled every
    ``dt`` s (the rate held at the interval's mean), from the identity."""
    q = torch.zeros(omega.shape[:-2] + (4,), dtype=omega.dtype)
    q[..., 0] = 1.0
    out = [q]
    for i in range(omega.shape[-2] - 1):
        w = 0.5 * (omega[..., i, :] + omega[..., i + 1, :])
        angle = w.norm(dim=-1, keepdim=True) * dt
        axis = w / w.norm(dim=-1, keepdim=True).clamp_min(1e-300)
        dq = torch.cat([torch.cos(angle / 2), axis * torch.sin(angle / 2)], -1)
        w0, u0, w1, u1 = q[..., :1], q[..., 1:], dq[..., :1], dq[..., 1:]
        q = torch.cat([w0 * w1 - (u0 * u1).sum(-1, keepdim=True), w0 * u1 + w1 * u0 + cross(u0, u1)], -1)
        out.append(q)
    return torch.stack(out, -2)


def window_weights(intervals: int, window: int) -> torch.Tensor:
    """Weights (K, n) that turn per-interval equations into differences of adjacent means of
    ``window`` samples (samples 1.., as the classifier's means cover (0, duration])."""
    means = intervals // window
    weights = torch.zeros(max(means - 1, 0), intervals, dtype=torch.float64)
    for k in range(means - 1):
        for j in range(1 + k * window, 1 + (k + 1) * window):  # w_j+w - w_j = sum of intervals j..j+w-1
            weights[k, j : j + window] += 1.0 / window
    return weights


@dataclass(frozen=True)
class InertiaEstimate:
    """Per telemetry series (R of them): ``parameters`` (R, 6) kg m^2 (``PARAMETERS``) and their
    ``covariance`` (R, 6, 6); ``disturbance`` (R, 3) N m and ``thruster_error`` (R, N) (relative)
    as estimated; ``chi2`` (R,) of the residuals and ``dof`` their degrees of freedom."""

    parameters: torch.Tensor
    covariance: torch.Tensor
    disturbance: torch.Tensor
    thruster_error: torch.Tensor
    chi2: torch.Tensor
    dof: int

    @property
    def inertia(self) -> torch.Tensor:
        """(R, 3, 3) kg m^2."""
        return inertia_matrix(self.parameters)

    @property
    def sigma(self) -> torch.Tensor:
        """1-sigma (R, 6) of the parameters."""
        return self.covariance.diagonal(dim1=-2, dim2=-1).sqrt()


def estimate_inertia(
    manifest: Manifest,
    sequence: Sequence,
    t: np.ndarray,
    rates: np.ndarray,
    wheel_speed: np.ndarray,
    com=None,
    window: int = 5,
    uncertainty: float = 0.0,
) -> InertiaEstimate:
    """The inertia of each telemetry series.

    t (T,) s with sample 0 at t = 0 before any actuation, at the manifest's gyro rate; rates
    (R, T, 3) rad/s measured; wheel_speed (R, T, M) rad/s relative to the body; ``com`` (3,) or
    (R, 3) m: the centre of mass that thrusters given by position act about. ``window``: gyro
    samples per mean of the filtered form. The rows' noise covariance takes the inertia as the mean
    of the manifest's configurations: from the estimate itself, it would feed back (an axis the
    sequence barely excites would shrink, weigh its rows more, and shrink further). ``uncertainty``
    > 0: each thruster's tilt (a small rotation of its torque, three per thruster) is an unknown
    too, with the manifest's ``[uncertainty]`` sigma times it as prior.
    """
    dt_s = 1.0 / manifest.gyro.rate_hz
    sample_steps = steps_in(dt_s, manifest.simulation.dt)
    w = torch.as_tensor(rates, dtype=torch.float64)
    R, T = w.shape[:2]
    n = T - 1
    check_gyro_times(t, dt_s)
    weights = window_weights(n, window)  # (K, n)
    K = weights.shape[0]
    if 3 * K < 6:
        raise ValueError(
            f"{n} gyro intervals give {K} window differences of {window} samples: too few for 6 inertia "
            "parameters; use a longer sequence or a smaller window"
        )
    thr, noise = manifest.thrusters, manifest.noise
    openings = thruster_openings(manifest, sequence, sample_steps)  # (n, N) s
    if openings.shape[0] != n:
        raise ValueError(f"the sequence covers {openings.shape[0]} gyro intervals, the telemetry {n}")
    axes = torch.as_tensor(manifest.wheels.axes, dtype=torch.float64)
    h = manifest.wheels.rotor_inertia * (
        torch.as_tensor(wheel_speed, dtype=torch.float64)[..., None] * axes
    ).sum(-2)
    trap = lambda f: 0.5 * dt_s * (f[:, 1:] + f[:, :-1])  # noqa: E731  (R, n, ...) interval integrals

    # the parts of each interval's equation that do not depend on the unknowns
    layout = ActionLayout.of(manifest)
    slots = slot_of_samples(sequence, np.asarray(t, dtype=float))
    rods = torch.as_tensor(np.stack([layout.split(a)[2] for a in sequence.actions]), dtype=torch.float64)
    dipole = rods.clamp(-1, 1)[slots] * manifest.magnetorquers.max_dipole  # (n, 3)
    field = torch.as_tensor(manifest.magnetorquers.field_inertial, dtype=torch.float64)
    b_body = rotate_to_body(gyro_attitude(w, dt_s), field)  # (R, T, 3)
    b_mid = 0.5 * (b_body[:, 1:] + b_body[:, :-1])
    per_rod = cross(torch.diag_embed(dipole).expand(R, n, 3, 3).transpose(-1, -2), b_mid[:, :, None]) * dt_s
    per_rod = per_rod.transpose(-1, -2)  # (R, n, 3, 3) N m s: column a is rod a's torque impulse
    known = per_rod.sum(-1) - (h[:, 1:] - h[:, :-1]) - trap(cross(w, h))  # (R, n, 3)
    inertia_rows = inertia_operator(w[:, 1:] - w[:, :-1]) + trap(
        skew(w) @ inertia_operator(w)
    )  # (R, n, 3, 6)

    if thr.torque is not None:
        torques = torch.as_tensor(thr.torque).expand(R, 3, -1)  # (R, 3, N) N m at full output
    else:
        torques = torch.as_tensor(np.stack([thr.torque_about(c) for c in np.broadcast_to(com, (R, 3))]))
    per_thruster = openings[None, :, None, :] * torques[:, None]  # (R, n, 3, N) N m s at nominal output
    steady = -dt_s * torch.eye(3, dtype=torch.float64).expand(R, n, 3, 3)
    # a tilt theta of couple k turns its torque by theta x tau_k = -[tau_k]x theta; of a thruster at
    # arm a_k from the centre of mass, its force: a_k x (theta x F_k) = -[a_k]x [F_k]x theta
    if thr.torque is not None:
        turned = -skew(torques.transpose(-1, -2))  # (R, N, 3, 3): torque change per unit rotation
    else:
        arms = (
            torch.as_tensor(thr.positions) - torch.as_tensor(np.array(np.broadcast_to(com, (R, 3))))[:, None]
        )
        turned = -skew(arms) @ skew(torch.as_tensor(thr.forces))
    tilts = (openings[None, :, :, None, None] * turned[:, None]).permute(0, 1, 3, 2, 4).flatten(-2)
    tilt_sigma = uncertainty * manifest.uncertainty.thruster_tilt_sigma
    tilts = tilts if tilt_sigma > 0 else tilts[..., :0]  # (R, n, 3, 3 N) N m s per rad
    A = torch.cat([inertia_rows, steady, -per_thruster, -per_rod, -tilts], -1)
    impulse = per_thruster.sum(-1)
    A = torch.einsum("kn,rnip->rkip", weights, A).flatten(1, 2)  # (R, 3K, P)
    y = torch.einsum("kn,rni->rki", weights, impulse + known).flatten(1, 2)
    precision = torch.zeros(A.shape[-1], dtype=torch.float64)  # flat on the inertia
    N = manifest.n_thrusters
    priors = ((6, 3, noise.disturbance_torque_sigma), (9, N, noise.thruster_scale_sigma),
              (9 + N, 3, noise.dipole_sigma), (12 + N, tilts.shape[-1], tilt_sigma))  # fmt: skip
    for first, width, sigma in priors:
        precision[first : first + width] = 1.0 / sigma**2 if sigma > 0 else 1e30
    reference = np.mean([c.massprops.inertia for c in manifest.configurations], 0)
    sigma2 = max(manifest.gyro.noise_sigma, 1e-12) ** 2 / window  # a perfect gyro: least squares alone
    off = torch.ones(K - 1, dtype=torch.float64)
    band = 2.0 * torch.eye(K, dtype=torch.float64) - torch.diag(off, 1) - torch.diag(off, -1)
    inertia = torch.as_tensor(reference, dtype=torch.float64)
    S = sigma2 * inertia @ inertia.T  # (3, 3) noise of a window mean, times I
    L = torch.linalg.cholesky(torch.einsum("kl,ij->kilj", band, S).reshape(3 * K, 3 * K))  # one for all
    Aw = torch.linalg.solve_triangular(L, A, upper=False)
    yw = torch.linalg.solve_triangular(L, y[..., None], upper=False)[..., 0]
    P = Aw.transpose(-1, -2) @ Aw + torch.diag(precision)
    # the gyro noise is in the regressors too (L(dw) p): E[E^T C^-1 E] is taken off, else the
    # estimate shrinks (errors in variables), the more so the smaller the window
    W = torch.cholesky_inverse(L).unflatten(-1, (K, 3)).unflatten(-3, (K, 3))  # (K, 3, K, 3)
    bias = sigma2 * torch.einsum("kl,aip,kilj,ajq->pq", band, UNIT_OPERATORS, W, UNIT_OPERATORS)
    # where the sequence excites little, the correction would take most of the information on p
    # (the Schur complement: what is left once the other unknowns are estimated too): it is
    # scaled down to half of that, and the shrinkage it leaves is added to the covariance
    marginal = P[:, :6, :6] - P[:, :6, 6:] @ torch.linalg.solve(P[:, 6:, 6:], P[:, 6:, :6])
    chol = torch.linalg.cholesky(marginal)
    half = torch.linalg.solve_triangular(chol, bias.expand(R, 6, 6), upper=False)
    share = torch.linalg.eigvalsh(torch.linalg.solve_triangular(chol, half.transpose(-1, -2), upper=False))
    scale = (0.5 / share.amax(-1).clamp_min(1e-300)).clamp_max(1.0)
    corrected = P.clone()
    corrected[:, :6, :6] -= scale[:, None, None] * bias
    x = torch.linalg.solve(corrected, (Aw.transpose(-1, -2) @ yw[..., None]))[..., 0]
    residual = yw - (Aw @ x[..., None])[..., 0]
    chi2_value = (residual**2).sum(-1) + (precision.clamp_max(1e20) * x**2).sum(-1)
    dof = max(3 * K - 6, 1)
    spread = torch.linalg.solve(corrected, torch.linalg.solve(corrected, P).transpose(-1, -2))
    covariance = spread[:, :6, :6] * (chi2_value / dof).clamp_min(1.0)[:, None, None]
    pull = torch.zeros_like(x)
    pull[:, :6] = (1.0 - scale)[:, None] * (bias @ x[:, :6, None])[
        ..., 0
    ]  # the uncorrected part of E[E^T W E] p
    shrinkage = torch.linalg.solve(corrected, pull[..., None])[
        :, :6, 0
    ]  # estimate minus truth, to first order
    covariance = covariance + shrinkage[:, :, None] * shrinkage[:, None, :]
    return InertiaEstimate(
        parameters=x[:, :6], covariance=covariance, disturbance=x[:, 6:9],
        thruster_error=x[:, 9 : 9 + manifest.n_thrusters], chi2=chi2_value, dof=dof,
    )  # fmt: skip


def bus_covariance(manifest: Manifest, config, uncertainty: float) -> torch.Tensor:
    """(6, 6) kg^2 m^4: the covariance of ``config``'s inertia parameters that the bus's errors
    of the manifest's ``[uncertainty]`` times ``uncertainty`` give, its central inertia's and its
    centre of mass's (the latter to first order, by central differences of
    ``vecsim.physics.hardware.massprops_as_built``)."""
    known = manifest.uncertainty
    sigma = uncertainty * torch.as_tensor(inertia_parameters(bus_inertia_sigma(manifest)))  # (6,)
    covariance = torch.diag(sigma**2)
    sigma, h = uncertainty * known.bus_com_sigma, 1e-3  # m
    if sigma > 0:
        craft = exact_spacecraft(manifest, (6,), draw_realisation(manifest, (6,), None))
        steps = torch.cat([torch.eye(3), -torch.eye(3)]).to(torch.float64) * h
        craft = dataclasses.replace(craft, bus_com_offset=steps)
        inertia, _ = massprops_as_built(config, manifest, craft)
        p = torch.stack([torch.as_tensor(inertia_parameters(i)) for i in inertia.numpy()])
        jacobian = ((p[:3] - p[3:]) / (2 * h)).T  # (6, 3) per m of the bus's centre of mass
        covariance = covariance + sigma**2 * jacobian @ jacobian.T
    return covariance


def classify_telemetry(
    manifest: Manifest,
    sequence: Sequence,
    t: np.ndarray,
    rates: np.ndarray,
    wheel_speed: np.ndarray,
    alpha: float = 1e-3,
    window: int = 5,
    configurations=None,
    uncertainty: float = 0.0,
) -> list[dict]:
    """Per telemetry series: the configuration nearest in Mahalanobis distance of the inertia
    estimate, "unknown" when even the nearest is beyond the chi-square quantile 1 - ``alpha``
    (6 degrees of freedom), with the estimate and its 1-sigma. Thrusters by position: each
    configuration is tried with its own centre of mass, and the estimate is the nearest one's.
    ``configurations``: the candidates (default: every configuration of the manifest).
    ``uncertainty`` > 0: the thrusters' tilts are estimated too (``estimate_inertia``), each
    candidate's inertia is as uncertain as the bus's errors make it (``bus_covariance``), and the
    answer is the most likely candidate under those spreads. ``log_likelihood``: of the estimate
    under each candidate; ``inertia_sigma``: the estimate's own 1-sigma."""
    configurations = list(manifest.configurations if configurations is None else configurations)
    names = [c.name for c in configurations]
    R, C = len(rates), len(names)
    targets = torch.as_tensor(np.stack([inertia_parameters(c.massprops.inertia) for c in configurations]))
    if manifest.thrusters.torque is not None:  # pure couples: one fit serves every configuration
        fit = estimate_inertia(
            manifest, sequence, t, rates, wheel_speed, window=window, uncertainty=uncertainty
        )
        parameters, covariance = fit.parameters[:, None], fit.covariance[:, None]  # (R, 1, ...)
    else:  # series r with configuration c's centre of mass at r * C + c
        coms = np.tile(np.stack([c.massprops.com for c in configurations]), (R, 1))
        fit = estimate_inertia(manifest, sequence, t, np.repeat(rates, C, 0), np.repeat(wheel_speed, C, 0),
                               com=coms, window=window, uncertainty=uncertainty)  # fmt: skip
        parameters, covariance = fit.parameters.unflatten(0, (R, C)), fit.covariance.unflatten(0, (R, C))
    diff = parameters - targets  # (R, C, 6)
    spread = covariance.expand(R, C, 6, 6)  # of the estimate about each candidate's inertia
    if uncertainty > 0:  # and what the bus's errors leave unknown of that inertia
        spread = spread + torch.stack([bus_covariance(manifest, c, uncertainty) for c in configurations])
    d2 = (diff * torch.linalg.solve(spread, diff[..., None])[..., 0]).sum(-1)
    loglik = -0.5 * (d2 + torch.linalg.slogdet(spread)[1] + 6 * math.log(2 * math.pi))  # (R, C)
    own = lambda x, r, c: x[r, min(c, x.shape[1] - 1)]  # noqa: E731  the fit of configuration c
    threshold = float(chi2.ppf(1.0 - alpha, 6))
    results = []
    for r in range(d2.shape[0]):
        # with the bus's errors the candidates' spreads differ: the most likely, not the nearest
        nearest = int(torch.argmax(loglik[r]) if uncertainty > 0 else torch.argmin(d2[r]))
        known = bool(d2[r, nearest] <= threshold)
        others = sorted(float(v) for v in d2[r])
        sigma = own(covariance, r, nearest).diagonal().sqrt()
        results.append({
            "configuration": names[nearest] if known else "unknown", "known": known,
            "nearest": names[nearest], "margin": others[1] - others[0] if C > 1 else None,
            "distances": {name: float(v) for name, v in zip(names, d2[r])}, "threshold": threshold,
            "log_likelihood": {name: float(v) for name, v in zip(names, loglik[r])},
            "inertia": inertia_matrix(own(parameters, r, nearest)).tolist(),
            "inertia_sigma": dict(zip(PARAMETERS, sigma.tolist())),
        })  # fmt: skip
    return results
