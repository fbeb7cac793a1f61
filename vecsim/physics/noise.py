"""Noise of one simulated realisation: actuation errors, disturbance, initial rate, gyro (paper 3.5).

Every simulated spacecraft draws its own ``Realisation``: per-thruster output scale, per-wheel
voltage scale, per-rod dipole scale, a constant unknown disturbance torque, an unknown initial body
rate, and a constant gyro bias. The gyro adds white noise to every sample (``measure_rates``).
Draws come from a seeded CPU ``torch.Generator`` in float64 and are then moved to the target device
and dtype, so a seed gives the same numbers on CPU and CUDA.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from vecsim.inputs.manifest import Manifest


@dataclass(frozen=True)
class Realisation:
    """Per-spacecraft noise draws; leading shape ``*S`` is the batch.

    thruster_scale (*S, N), wheel_voltage_scale (*S, M), dipole_scale (*S, 3): multiplicative
    output factors (1 = nominal); disturbance_torque (*S, 3) N m in body axes; omega0 (*S, 3)
    rad/s initial body rate; gyro_bias (*S, 3) rad/s.
    """

    thruster_scale: torch.Tensor
    wheel_voltage_scale: torch.Tensor
    dipole_scale: torch.Tensor
    disturbance_torque: torch.Tensor
    omega0: torch.Tensor
    gyro_bias: torch.Tensor


def draw_realisation(
    manifest: Manifest,
    batch_shape: tuple,
    generator: torch.Generator | None,
    *,
    dtype=torch.float64,
    device=None,
) -> Realisation:
    """Draw the noise of ``batch_shape`` spacecraft from the manifest's 1-sigma values
    (``scale_noise`` multiplies them). ``generator=None`` gives the nominal, noise-free
    realisation."""
    shape = tuple(batch_shape)
    noise, gyro = manifest.noise, manifest.gyro
    specs = (
        ("thruster_scale", manifest.n_thrusters, 1.0, noise.thruster_scale_sigma),
        ("wheel_voltage_scale", manifest.n_wheels, 1.0, noise.wheel_voltage_sigma),
        ("dipole_scale", 3, 1.0, noise.dipole_sigma),
        ("disturbance_torque", 3, 0.0, noise.disturbance_torque_sigma),
        ("omega0", 3, 0.0, noise.omega0_sigma),
        ("gyro_bias", 3, 0.0, gyro.bias_sigma),
    )
    draws = {}
    for name, width, mean, sigma in specs:
        value = torch.full(shape + (width,), mean, dtype=torch.float64)
        if generator is not None:
            value = value + sigma * torch.randn(shape + (width,), generator=generator, dtype=torch.float64)
        draws[name] = value.to(dtype=dtype, device=device)
    return Realisation(**draws)


def scale_noise(manifest: Manifest, sensor: float = 1.0, actuation: float = 1.0) -> Manifest:
    """The manifest with its noise multiplied (robustness sweeps, paper Figs. 17-18).

    ``sensor`` multiplies the gyro's white noise and bias sigmas; ``actuation`` multiplies the
    thruster, wheel-voltage and dipole output errors and the disturbance torque. The initial-rate
    spread is left as it is: it is neither (the classifier works on rates relative to the first
    sample, so it cancels).
    """
    for name, factor in (("sensor", sensor), ("actuation", actuation)):
        if not factor > 0 or factor == float("inf"):
            raise ValueError(f"{name} noise multiplier must be a finite number > 0, got {factor!r}")
    gyro, noise = manifest.gyro, manifest.noise
    return dataclasses.replace(
        manifest,
        gyro=dataclasses.replace(
            gyro, noise_sigma=gyro.noise_sigma * sensor, bias_sigma=gyro.bias_sigma * sensor
        ),
        noise=dataclasses.replace(
            noise,
            thruster_scale_sigma=noise.thruster_scale_sigma * actuation,
            wheel_voltage_sigma=noise.wheel_voltage_sigma * actuation,
            dipole_sigma=noise.dipole_sigma * actuation,
            disturbance_torque_sigma=noise.disturbance_torque_sigma * actuation,
        ),
    )


def measure_rates(
    omega_true: torch.Tensor,
    gyro_bias: torch.Tensor,
    noise_sigma: float,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """Gyro output (*S, T, 3) rad/s: true rates (*S, T, 3) plus bias (*S, 3) plus white noise.

    ``generator=None`` adds the bias only.
    """
    measured = omega_true + gyro_bias[..., None, :]
    if generator is not None and noise_sigma > 0.0:
        white = torch.randn(omega_true.shape, generator=generator, dtype=torch.float64)
        measured = measured + noise_sigma * white.to(dtype=omega_true.dtype, device=omega_true.device)
    return measured
