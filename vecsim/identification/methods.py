"""The identification methods behind one interface: built for a manifest's candidate
configurations and a sequence, each answers ``identify(t, rates, wheel_speed)`` with one dict per
telemetry series: ``configuration`` (a name, or "unknown" beyond the method's open-set threshold),
``nearest``, ``distances`` (the method's ``measure`` to each candidate), ``threshold`` and ``known``,
and what else the method knows (least squares: the inertia estimate with its 1-sigma).

- ``softdtw``: the soft-DTW barycenter classifier (``vecsim.identification.classifier``), on the
  classifier's preprocessing of the rates; threshold calibrated on held-out responses.
- ``softdtw-hw``: the soft-DTW barycenter classifier made again, with the same preprocessing, from
  responses of spacecraft drawn with the manifest's ``[uncertainty]`` at its stated size (as many
  per configuration as the classifier's calibration used, at least 20): what is hard to model,
  learned from data.
- ``lsq``: the inertia by least squares on Euler's equation (``vecsim.identification.least_squares``),
  the nearest configuration in Mahalanobis distance, threshold the chi-square quantile 1 - alpha;
  needs the wheel speeds.
- ``lsq-hw``: the same with each thruster's tilt estimated too, within the manifest's
  ``[uncertainty]``, and each candidate's inertia as uncertain as the bus's errors make it.
- ``likelihood``: every candidate simulated under the sequence with the response changes of each
  actuation error (``vecsim.identification.likelihood``), the most likely one, threshold the
  chi-square quantile 1 - alpha; assumes the hardware is the manifest's.
- ``limit``: the same likelihood told the noise and the hardware deviations' size the recordings
  were drawn with (``Limit``): the Bayes classifier, to first order in the errors.
- ``limit-mc``: the Bayes classifier told the same, by Monte Carlo over the hardware
  (``vecsim.identification.monte_carlo``): thousands of spacecraft drawn and simulated, the output
  errors kept linear; no open set.
- ``marginal``: the same likelihood with the hardware deviations of the manifest's
  ``[uncertainty]`` (bus inertia and centre of mass, thruster and wheel tilts, gyro scale and
  misalignment) integrated out at their stated size, linearised as the actuation errors are: the
  configurations compared by their evidence, not by a model that assumes the hardware exact.

Each method's ``probabilities(results)`` gives a probability per candidate: the posterior under
equal priors for the model-based methods; for the soft-DTW ones, the softmax of minus the soft-DTW
distances over a temperature fitted to simulated responses (``calibrate``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.optimize import minimize_scalar

from vecsim.identification.classifier import BarycenterClassifier
from vecsim.identification.least_squares import classify_telemetry
from vecsim.identification.likelihood import classify_by_likelihood
from vecsim.identification.monte_carlo import classify_by_monte_carlo, hardware_shifts
from vecsim.identification.preprocessing import TelemetryError, telemetry_series
from vecsim.inputs.manifest import Manifest
from vecsim.inputs.massprops import Configuration
from vecsim.inputs.sequence import Sequence
from vecsim.physics.hardware import draw_spacecraft
from vecsim.physics.simulate import simulate


class SoftDTW:
    """The barycenter classifier of a run or a ``classifier.pt``; its configurations are the
    candidates. With a ``temperature`` (``calibrate``), ``probabilities`` are the softmax of
    minus the soft-DTW distances over it."""

    name, measure, needs_wheel_speeds = "softdtw", "soft-DTW", False

    def __init__(self, classifier: BarycenterClassifier, temperature: float | None = None):
        self.classifier = classifier
        self.temperature = temperature

    def identify(self, t: np.ndarray, rates: np.ndarray, wheel_speed=None, source: str = "") -> list[dict]:
        """Per series of rates (R, T, 3) rad/s at times t (T,) s."""
        c = self.classifier
        return c.classify(telemetry_series(t, rates, c.duration, c.sample_hz, c.rate_scale, source))

    def calibrate(self, manifest: Manifest, sequence: Sequence, configurations: list, seed: int = 2**30 + 2):
        """Fit the temperature to simulated responses of the manifest's spacecraft (``seed``'s)."""
        series, truth = calibration_series(self.classifier, manifest, sequence, configurations, seed, 0.0)
        order = [self.classifier.configurations.index(c.name) for c in configurations]  # its columns
        self.temperature = fit_temperature(self.classifier.distances(series), np.array(order)[truth])

    def probabilities(self, results: list[dict]) -> list[dict] | None:
        """Per result, the probability of each candidate (name -> p); None without a temperature."""
        if self.temperature is None:
            return None
        names = self.classifier.configurations
        d = np.array([[r["distances"][n] for n in names] for r in results])
        return [dict(zip(names, row)) for row in softmax(-d / self.temperature).tolist()]


class LearnedUnderUncertainty(SoftDTW):
    """``softdtw-hw`` (module docstring): barycenters from simulated responses of spacecraft drawn
    with the manifest's ``[uncertainty]`` (``vecsim.physics.hardware``), the threshold and the
    temperature from as many held-out ones. ``seed``'s draws lie apart from those of any command's
    seed below it (``eval.classifiers`` draws from its --seed up)."""

    name = "softdtw-hw"

    def __init__(
        self, classifier: BarycenterClassifier, manifest: Manifest, sequence: Sequence, configurations: list,
        seed: int = 2**30,
    ):  # fmt: skip
        train, labels = calibration_series(classifier, manifest, sequence, configurations, seed, 1.0)
        held_out, truth = calibration_series(classifier, manifest, sequence, configurations, seed + 1, 1.0)
        names = [c.name for c in configurations]
        learned = BarycenterClassifier.fit(
            train, [names[k] for k in labels], gamma=classifier.gamma, sample_hz=classifier.sample_hz,
            rate_scale=classifier.rate_scale, duration=classifier.duration, X_held_out=held_out,
            y_held_out=[names[k] for k in truth], sequence=classifier.sequence,
            calibration={**classifier.calibration, "uncertainty": 1.0, "seed": seed},
        )  # fmt: skip
        super().__init__(learned, fit_temperature(learned.distances(held_out), truth))

    def calibrate(self, manifest: Manifest, sequence: Sequence, configurations: list, seed: int = 0):
        """Its temperature is fitted when it is made."""


def calibration_series(
    classifier: BarycenterClassifier, manifest: Manifest, sequence: Sequence, configurations: list, seed: int,
    uncertainty: float,
) -> tuple[torch.Tensor, np.ndarray]:  # fmt: skip
    """Classifier series (C R, T, 3) of R simulated spacecraft per configuration (as many as the
    classifier's calibration used, at least 20), drawn with the manifest's ``[uncertainty]`` times
    ``uncertainty`` (the same spacecraft through every configuration), and each one's index in
    ``configurations``."""
    per = max(20, int(classifier.calibration.get("realisations", 20)))
    craft = draw_spacecraft(manifest, per, seed + HARDWARE_SEED, uncertainty) if uncertainty else None
    series = []
    for k, config in enumerate(configurations):
        out = simulate(manifest, config.stage, sequence, per, seed + 1000 * k, spacecraft=craft)
        series.append(telemetry_series(out["t"], out["omega_measured"], classifier.duration,
                                       classifier.sample_hz, classifier.rate_scale))  # fmt: skip
    return torch.cat(series), np.repeat(np.arange(len(configurations)), per)


def softmax(scores: np.ndarray) -> np.ndarray:
    """Rows of ``scores`` (R, C) as probabilities."""
    shifted = np.exp(scores - scores.max(-1, keepdims=True))
    return shifted / shifted.sum(-1, keepdims=True)


def fit_temperature(distances: torch.Tensor, truth: np.ndarray) -> float:
    """The temperature T that maximises the likelihood of the true labels ``truth`` (n,) under
    softmax(-distances / T) (``distances`` (n, C)): temperature scaling (Guo et al., 2017, "On
    Calibration of Modern Neural Networks"), searched over log T."""
    d = np.asarray(distances, dtype=np.float64)
    spread = max(float(np.ptp(d)), 1e-12)

    def nll(log_t: float) -> float:
        scores = -d / math.exp(log_t)
        scores = scores - scores.max(-1, keepdims=True)
        return float(-(scores[np.arange(len(d)), truth] - np.log(np.exp(scores).sum(-1))).mean())

    found = minimize_scalar(nll, bounds=(math.log(spread) - 15, math.log(spread) + 5), method="bounded")
    return math.exp(found.x)


class _Classical:
    """A method of the manifest's model: the recording's ``sequence`` and the candidate
    ``configurations``, "unknown" beyond the chi-square quantile 1 - ``alpha``."""

    def __init__(
        self, manifest: Manifest, sequence: Sequence, configurations: list[Configuration], alpha: float = 1e-3
    ):
        self.manifest = manifest
        self.sequence = sequence
        self.configurations = list(configurations)
        self.alpha = alpha

    def calibrate(self, manifest: Manifest, sequence: Sequence, configurations: list, seed: int = 0):
        """Nothing to fit: the probabilities come from the model."""

    def probabilities(self, results: list[dict]) -> list[dict]:
        """Per result, the posterior of each candidate (name -> p) under equal priors."""
        names = [c.name for c in self.configurations]
        scores = np.array([[self.log_likelihood(r, n) for n in names] for r in results])
        return [dict(zip(names, row)) for row in softmax(scores).tolist()]


class LeastSquares(_Classical):
    name, measure, needs_wheel_speeds = "lsq", "Mahalanobis^2", True
    uncertainty = 0.0  # of the manifest's [uncertainty] it allows for

    def identify(self, t: np.ndarray, rates: np.ndarray, wheel_speed=None, source: str = "") -> list[dict]:
        """Per series of rates (R, T, 3) rad/s with wheel speeds (R, T, M) rad/s at times t (T,) s."""
        if wheel_speed is None:
            raise TelemetryError(f"{source or 'telemetry'}: least squares needs the wheel speeds")
        if wheel_speed.shape[:2] != rates.shape[:2]:
            raise TelemetryError(
                f"{source or 'telemetry'}: wheel speeds {wheel_speed.shape} do not match rates {rates.shape}"
            )
        return classify_telemetry(
            self.manifest, self.sequence, t, rates, wheel_speed, alpha=self.alpha,
            configurations=self.configurations, uncertainty=self.uncertainty,
        )  # fmt: skip

    @staticmethod
    def log_likelihood(result: dict, name: str) -> float:
        return result["log_likelihood"][name]


class Likelihood(_Classical):
    name, measure, needs_wheel_speeds = "likelihood", "chi-square", False
    uncertainty = 0.0  # of the manifest's [uncertainty] it integrates out

    def identify(self, t: np.ndarray, rates: np.ndarray, wheel_speed=None, source: str = "") -> list[dict]:
        """Per series of rates (R, T, 3) rad/s at the manifest's gyro rate, times t (T,) s from 0."""
        return classify_by_likelihood(
            self.manifest, self.sequence, t, rates, alpha=self.alpha, configurations=self.configurations,
            uncertainty=self.uncertainty,
        )  # fmt: skip

    @staticmethod
    def log_likelihood(result: dict, name: str) -> float:
        return result["log_likelihood"][name]


class Marginal(Likelihood):
    name = "marginal"
    uncertainty = 1.0


class LeastSquaresUnderUncertainty(LeastSquares):
    name = "lsq-hw"
    uncertainty = 1.0


class MonteCarloLimit(_Classical):
    """``limit-mc``: the Bayes classifier told the noise and the hardware deviations' size, by
    Monte Carlo over the hardware (``vecsim.identification.monte_carlo``): the check that the
    linearised ``limit`` is the limit. The draws are made once, for every recording."""

    name, measure, needs_wheel_speeds = "limit-mc", "-log evidence", False

    def __init__(self, manifest, sequence, configurations, alpha: float = 1e-3, uncertainty: float = 0.0):
        super().__init__(manifest, sequence, configurations, alpha)
        self.shifts = hardware_shifts(manifest, sequence, self.configurations, uncertainty)

    def identify(self, t: np.ndarray, rates: np.ndarray, wheel_speed=None, source: str = "") -> list[dict]:
        """Per series of rates (R, T, 3) rad/s at the manifest's gyro rate, times t (T,) s from 0."""
        return classify_by_monte_carlo(
            self.manifest, self.sequence, t, rates, self.configurations, self.shifts
        )

    @staticmethod
    def log_likelihood(result: dict, name: str) -> float:
        return result["log_likelihood"][name]


class Limit(Likelihood):
    """The Bayes classifier of recordings whose noise and hardware deviations are those of
    ``manifest`` and ``uncertainty`` times its ``[uncertainty]``, when the method is told both: the
    configurations' responses are Gaussian in the errors to first order, and the marginal
    likelihood with the true priors is then the most accurate classifier there is. What a method
    falls short of it is the method's; what it falls short of 1 is the sequence's."""

    name = "limit"

    def __init__(self, manifest, sequence, configurations, alpha: float = 1e-3, uncertainty: float = 0.0):
        super().__init__(manifest, sequence, configurations, alpha)
        self.uncertainty = uncertainty


TOLD = ("limit", "limit-mc")  # told the truth the recordings were drawn with
METHODS = {
    method.name: method
    for method in (
        SoftDTW,
        LeastSquares,
        Likelihood,
        Marginal,
        LearnedUnderUncertainty,
        LeastSquaresUnderUncertainty,
        Limit,
        MonteCarloLimit,
    )
}
HARDWARE_SEED = 7919  # added to a seed for the spacecraft's hardware, apart from every recording's


def build_method(
    name: str,
    classifier: BarycenterClassifier,
    manifest: Manifest,
    sequence: Sequence,
    configurations: list[Configuration],
    alpha: float = 1e-3,
    uncertainty: float = 0.0,
):
    """The method ``name`` (a key of ``METHODS``) for a recording of ``sequence`` on ``manifest``;
    ``limit`` and ``limit-mc`` are told the ``uncertainty`` the recordings were drawn with."""
    if name not in METHODS:
        raise ValueError(f"unknown identification method {name!r}; known: {', '.join(METHODS)}")
    if name == "softdtw":
        return SoftDTW(classifier)
    if name == "softdtw-hw":
        return LearnedUnderUncertainty(classifier, manifest, sequence, configurations)
    if name in TOLD:
        return METHODS[name](manifest, sequence, configurations, alpha, uncertainty)
    return METHODS[name](manifest, sequence, configurations, alpha)
