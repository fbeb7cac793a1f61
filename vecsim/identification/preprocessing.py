"""The classifier's preprocessing, one definition used by the environment's reward, design,
calibration, the benchmarks and recorded telemetry: the gyro rates are averaged over each period of
``sample_hz`` (a boxcar, which cuts white noise by the square root of the samples averaged, where
picking every n-th sample would keep all of it), taken relative to the first average (the unknown
initial rate cancels) and multiplied by ``rate_scale`` (rad/s -> mrad/s at 1000: soft-DTW with gamma
of order 1 needs differences of order 1).
"""

from __future__ import annotations

import numpy as np
import torch

from vecsim.inputs.limits import SAMPLING_RTOL


class TelemetryError(ValueError):
    """Telemetry that cannot be classified; the message names the problem."""


def boxcar_means(rates: torch.Tensor, every: int) -> torch.Tensor:
    """Means (*S, T, 3) of each ``every`` consecutive samples of rates (*S, T * every, 3)."""
    return rates.unflatten(-2, (-1, every)).mean(-2)


def relative_series(means: torch.Tensor, rate_scale: float) -> torch.Tensor:
    """The classifier's series (*S, T, 3): means (*S, T, 3) rad/s relative to the first, times
    ``rate_scale``."""
    return (means - means[..., :1, :]) * rate_scale


def classifier_series(samples: torch.Tensor, every: int, rate_scale: float) -> torch.Tensor:
    """The classifier's series (*S, T, 3) of gyro samples (*S, 1 + T * every, 3) rad/s taken at
    t = 0 (before any actuation, left out) and every gyro period after."""
    return relative_series(boxcar_means(samples[..., 1:, :], every), rate_scale)


def telemetry_series(
    t: np.ndarray, rates: np.ndarray, duration: float, sample_hz: float, rate_scale: float, source="telemetry"
) -> torch.Tensor:
    """Series (R, T, 3) of recorded telemetry, as the classifier sees them.

    t (n,) s since the sequence started, evenly spaced (each sample within ``SAMPLING_RTOL`` of a
    step of its regular time), with a sample at t = 0 (the state before any actuation); rates
    (R, n, 3) rad/s. The means cover (0, duration], ``duration * sample_hz`` of them.
    """
    if len(t) < 2:
        raise TelemetryError(f"{source}: needs at least 2 samples, got {len(t)}")
    dt = np.diff(t)
    if not (np.abs(dt - dt.mean()) <= SAMPLING_RTOL * dt.mean()).all():
        raise TelemetryError(
            f"{source}: samples are not evenly spaced, within {SAMPLING_RTOL:g} of a step "
            f"(steps from {dt.min():.9g} to {dt.max():.9g} s)"
        )
    n = round(1.0 / (sample_hz * dt.mean()))  # samples a classifier window
    step = 1.0 / (sample_hz * max(n, 1))  # what a whole multiple of the classifier's rate steps by
    slack = SAMPLING_RTOL * step
    if n < 1 or not (np.abs(t - t[0] - step * np.arange(len(t))) <= slack).all():  # no drift either
        raise TelemetryError(
            f"{source}: cannot resample {1 / dt.mean():.6g} Hz telemetry to the classifier's "
            f"{sample_hz:g} Hz: the rate must be a whole multiple of it, within {SAMPLING_RTOL:g} of a "
            "step over the whole recording"
        )
    windows = round(duration * sample_hz)
    start = int(np.argmin(np.abs(t))) + 1  # the sample at t = 0 is the state before any actuation
    if abs(t[start - 1]) > slack or len(t) - start < windows * n:
        raise TelemetryError(
            f"{source}: covers {t[0]:g} to {t[-1]:g} s, but the sequence runs from 0 to {duration:g} s "
            "(and needs a sample at t = 0)"
        )
    body = torch.as_tensor(rates[:, start : start + windows * n], dtype=torch.float64)
    return relative_series(boxcar_means(body, n), rate_scale)
