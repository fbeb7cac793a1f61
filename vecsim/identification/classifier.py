"""Identification of a configuration from its gyro response (``vecsim.identification.preprocessing``
gives the series it reads).

**Classifier** (``BarycenterClassifier``): one soft-DTW barycenter per configuration, fitted to
labelled responses; a response is the configuration of its nearest barycenter, or "unknown" when
even the nearest is beyond the open-set threshold (``open_set_threshold``). ``save`` and ``load``
read and write ``classifier.pt``: plain tensors, numbers and strings (``torch.load`` with
``weights_only=True``), everything needed without the RL stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vecsim.identification.preprocessing import TelemetryError
from vecsim.inputs.files import replacing
from vecsim.inputs.limits import MAX_GAMMA, MAX_SEED, MIN_GAMMA, RATE_SCALE_RANGE
from vecsim.softdtw.barycenter import softdtw_barycenter
from vecsim.softdtw.metric import cdist_soft_dtw

FORMAT = 2  # classifier.pt; format 1 (the same keys, duration only in the sequence) is read too


class ClassifierError(ValueError):
    """A classifier file that cannot be used; the message names the file and the problem."""


# ---------------------------------------------------------------------------------- the classifier
def open_set_threshold(own: torch.Tensor) -> float:
    """The largest soft-DTW (n,) from a response to its own configuration's barycenter, plus one
    spread (that maximum minus the median).

    The maximum alone, over 20 held-out responses, flagged about one true response in ten as
    unknown (measured); a wrong-mass payload still lands far beyond the widened threshold
    (``tests/test_identify.py``).
    """
    return float(own.max() + (own.max() - own.median()))


@dataclass
class BarycenterClassifier:
    """Nearest soft-DTW barycenter, with an open-set threshold (module docstring).

    configurations: names, one per barycenter; barycenters (C, T, 3) in the units of the series;
    gamma: soft-DTW smoothing; sample_hz, rate_scale: the preprocessing; duration: s of actuation
    the series cover; threshold: soft-DTW beyond which a response is "unknown". ``sequence`` is
    the actuation sequence's JSON slots when known (a trained run's), and ``calibration`` says how
    the classifier was made (manifest, scenario, stages, realisations, seed, held-out accuracy).
    """

    configurations: list
    barycenters: torch.Tensor
    gamma: float
    sample_hz: float
    rate_scale: float
    duration: float
    threshold: float
    sequence: list = field(default_factory=list)
    calibration: dict = field(default_factory=dict)

    @classmethod
    def fit(
        cls,
        X: torch.Tensor,
        y: list,
        *,
        gamma: float,
        sample_hz: float,
        rate_scale: float,
        duration: float,
        X_held_out: torch.Tensor | None = None,
        y_held_out: list | None = None,
        sequence: list | None = None,
        calibration: dict | None = None,
    ) -> BarycenterClassifier:
        """Barycenters of the series X (n, T, 3) of each label in y (n names; configurations in
        order of first appearance), and the threshold from the held-out series (the training
        series when none are given). With held-out series, ``calibration["held_out_accuracy"]``
        is the fraction of them whose nearest barycenter is their own."""
        X = torch.as_tensor(X, dtype=torch.float64)
        if X.ndim != 3 or len(y) != X.shape[0]:
            raise ValueError(
                f"X must be (n, T, d) with one label per series, got {tuple(X.shape)} and {len(y)}"
            )
        names = list(dict.fromkeys(y))
        labels = np.asarray(y, dtype=object)
        centers = torch.stack(
            [softdtw_barycenter(X[torch.as_tensor(labels == n)], gamma, max_iter=100) for n in names]
        )
        classifier = cls(
            configurations=names, barycenters=centers, gamma=float(gamma), sample_hz=float(sample_hz),
            rate_scale=float(rate_scale), duration=float(duration), threshold=math.inf,
            sequence=list(sequence or []), calibration=dict(calibration or {}),
        )  # fmt: skip
        check = X if X_held_out is None else torch.as_tensor(X_held_out, dtype=torch.float64)
        truth = torch.as_tensor([names.index(n) for n in (y if X_held_out is None else y_held_out)])
        dists = classifier.distances(check)
        if not torch.isfinite(dists).all():
            raise ValueError("the soft-DTW distances of the responses are not finite: nothing can be told")
        if bool((dists == dists.flatten()[0]).all()):
            raise ValueError(
                f"every response is at the same soft-DTW distance ({float(dists.flatten()[0]):.6g}) from "
                "every barycenter: these responses cannot tell the configurations apart"
            )
        classifier.threshold = open_set_threshold(dists[torch.arange(len(truth)), truth])
        if X_held_out is not None:
            classifier.calibration["held_out_accuracy"] = float((dists.argmin(1) == truth).double().mean())
        return classifier

    def distances(self, series: torch.Tensor) -> torch.Tensor:
        """Soft-DTW (R, C) of each series (R, T, 3) to each configuration's barycenter."""
        series = torch.as_tensor(series, dtype=torch.float64)
        if series.ndim != 3 or series.shape[1:] != self.barycenters.shape[1:]:
            raise TelemetryError(
                f"series of shape {tuple(series.shape[1:])} do not match the barycenters "
                f"{tuple(self.barycenters.shape[1:])}"
            )
        return cdist_soft_dtw(series, self.barycenters, self.gamma)

    def predict(self, series: torch.Tensor) -> torch.Tensor:
        """Index (R,) of the nearest configuration of each series (R, T, 3), threshold aside."""
        return self.distances(series).argmin(1)

    def classify(self, series: torch.Tensor) -> list[dict]:
        """Per series (R, T, 3): the configuration ("unknown" beyond the threshold), the nearest
        one, the distance to each, the margin of the nearest over the next (None with one
        configuration) and the threshold."""
        results = []
        for row in self.distances(series).numpy():
            order = np.argsort(row)
            best = int(order[0])
            known = bool(row[best] <= self.threshold)
            results.append({
                "configuration": self.configurations[best] if known else "unknown",
                "nearest": self.configurations[best],
                "distances": {name: float(d) for name, d in zip(self.configurations, row)},
                "margin": float(row[order[1]] - row[best]) if len(row) > 1 else None,
                "threshold": self.threshold,
                "known": known,
            })  # fmt: skip
        return results

    # ------------------------------------------------------------------------------ file format
    def save(self, path: str | Path) -> None:
        """Write ``classifier.pt`` (the module docstring); OSError when the file cannot be written."""
        try:
            self._save(path)
        except RuntimeError as err:  # torch reports a refused file as a RuntimeError
            raise OSError(f"{path}: cannot write the classifier ({str(err).splitlines()[0][:200]})") from None

    def _save(self, path) -> None:
        with replacing(path) as tmp:
            self._write(tmp)

    def _write(self, path) -> None:
        torch.save(
            {"format": FORMAT, "configurations": list(self.configurations), "barycenters": self.barycenters,
             "gamma": self.gamma, "sample_hz": self.sample_hz, "rate_scale": self.rate_scale,
             "duration": self.duration, "threshold": self.threshold, "sequence": self.sequence,
             "calibration": self.calibration},
            path,
        )  # fmt: skip

    @classmethod
    def load(cls, path: str | Path) -> BarycenterClassifier:
        """Read ``classifier.pt``; a file that is not one is a ``ClassifierError`` naming why."""
        path = Path(path)
        if not path.is_file():
            raise ClassifierError(f"{path}: no such classifier file")
        try:
            data = torch.load(path, weights_only=True)
        except Exception as err:  # a damaged or foreign file raises one of several types
            raise ClassifierError(
                f"{path}: not a classifier of this tool (unreadable: {type(err).__name__})"
            ) from None
        try:
            return cls._from_dict(data)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ClassifierError(f"{path}: not a classifier of this tool ({err})") from None

    @classmethod
    def _from_dict(cls, data) -> BarycenterClassifier:
        if isinstance(data, dict) and {"actor", "critic"} <= data.keys():
            raise ValueError("it is a training checkpoint (checkpoint.pt), not a classifier")
        if (
            not isinstance(data, dict)
            or isinstance(data.get("format"), bool)
            or data.get("format") not in (1, FORMAT)
        ):
            raise ValueError(
                f"format {data.get('format') if isinstance(data, dict) else type(data).__name__}"
            )
        sequence = list(data.get("sequence") or [])
        if "duration" in data:
            duration = data["duration"]
        else:  # format 1 of a trained run: the duration is the sequence's
            duration = sum(slot["duration"] for slot in sequence)
        centers, names = data["barycenters"], data["configurations"]
        if not isinstance(centers, torch.Tensor) or centers.ndim != 3 or not centers.is_floating_point():
            raise ValueError("barycenters must be a float tensor (C, T, d)")
        if not torch.isfinite(centers).all():
            raise ValueError("barycenters hold NaN or infinite values")
        if (
            not isinstance(names, list)
            or len(names) != len(centers)
            or not all(isinstance(n, str) for n in names)
        ):
            raise ValueError(f"{len(centers)} barycenters need as many configuration names, got {names!r}")
        if not names or len(set(names)) != len(names):
            raise ValueError(f"configuration names must be one or more and distinct, got {names!r}")
        numbers = {key: data[key] for key in ("gamma", "sample_hz", "rate_scale", "threshold")}
        numbers["duration"] = duration
        for key, value in numbers.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{key} must be a finite number, got {value!r}")
            if key != "threshold" and not value > 0:
                raise ValueError(f"{key} must be > 0, got {value!r}")
        for key, (low, high) in (("gamma", (MIN_GAMMA, MAX_GAMMA)), ("rate_scale", RATE_SCALE_RANGE)):
            if not low <= numbers[key] <= high:
                raise ValueError(f"{key} must be in [{low:g}, {high:g}], got {numbers[key]!r}")
        old = ("manifest", "scenario", "stages", "held_out_accuracy", "realisations", "seed")
        calibration = dict(data.get("calibration") or {k: data[k] for k in old if k in data})
        for key in ("manifest_digest", "scenario_digest"):
            if not isinstance(calibration.get(key, ""), str):
                raise ValueError(f"calibration {key} must be a string, got {calibration[key]!r}")
        for key, low, high in (("realisations", 1, 10_000), ("seed", 0, MAX_SEED)):
            value = calibration.get(key, low)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"calibration {key} must be an integer in {low}..{high}, got {value!r}")
        return cls(
            configurations=names, barycenters=centers.double(), sequence=sequence, calibration=calibration,
            **{k: float(v) for k, v in numbers.items()},
        )  # fmt: skip
