"""The identification classifier of a trained sequence: one soft-DTW barycenter per configuration.

After training, the deterministic policy's actuation sequence is fired at every candidate
configuration, ``realisations`` noisy spacecraft each. Since the configuration of each simulated
response is known, each configuration's barycenter is the soft-DTW barycenter of its own responses
(no clustering needed). A response is then identified as the configuration of the nearest
barycenter; the open-set threshold is the largest soft-DTW from a held-out response to its own
configuration's barycenter plus one spread (that maximum minus the median), so a response farther
than that from every barycenter is "unknown". The maximum alone, over 20 held-out responses,
flagged about one true response in ten as unknown (measured); a wrong-mass payload still lands far
beyond the widened threshold (tests/test_identify.py).

``classifier.pt`` holds plain tensors and strings (loadable with ``weights_only=True``) and everything
needed without the RL stack: the sequence, the preprocessing, the barycenters, the names.
"""

from __future__ import annotations

import dataclasses

import torch

from vecsim.barycenter import softdtw_barycenter
from vecsim.core import DeployerCore
from vecsim.manifest import Manifest
from vecsim.scenario import Scenario
from vecsim.sequence import Sequence, sequence_to_json
from vecsim.softdtw import cdist_soft_dtw

HELD_OUT_SEED_OFFSET = 1  # the held-out responses use seed + 1 (eval.robustness reuses them at 1x)


def simulate_series(manifest: Manifest, scenario: Scenario, sequence: Sequence, realisations: int, seed: int):
    """Classifier inputs (C, R, T, 3) of every candidate configuration under ``sequence``."""
    wide = dataclasses.replace(
        scenario, classifier=dataclasses.replace(scenario.classifier, realisations=realisations)
    )
    core = DeployerCore(manifest, wide, num_envs=1, seed=seed)
    core.reset()
    for action in sequence.actions:
        core.advance(torch.as_tensor(action)[None])
    series = core.series(0)
    return series.reshape(core.n_configs, realisations, *series.shape[1:]), core


def fit_classifier(
    manifest: Manifest, scenario: Scenario, sequence: Sequence, realisations: int = 20, seed: int = 1
) -> dict:
    """Barycenters (C, T, 3) from ``realisations`` responses per configuration and the open-set
    threshold from as many held-out ones (module docstring)."""
    train, core = simulate_series(manifest, scenario, sequence, realisations, seed)
    held_out, _ = simulate_series(manifest, scenario, sequence, realisations, seed + HELD_OUT_SEED_OFFSET)
    gamma = scenario.classifier.gamma
    centers = softdtw_barycenter(train, gamma, max_iter=100)  # (C, T, 3)
    dists = cdist_soft_dtw(held_out.reshape(-1, *held_out.shape[2:]), centers, gamma)
    truth = torch.arange(core.n_configs).repeat_interleave(realisations)
    own = dists[torch.arange(len(truth)), truth]
    accuracy = float((dists.argmin(1) == truth).double().mean())
    threshold = float(own.max() + (own.max() - own.median()))
    return {
        "format": 1,
        "manifest": manifest.source,
        "scenario": scenario.source,
        "configurations": [c.name for c in core.configurations],
        "stages": list(core.stages),
        "sequence": sequence_to_json(sequence, manifest),
        "gamma": gamma,
        "sample_hz": scenario.classifier.sample_hz,
        "rate_scale": scenario.classifier.rate_scale,
        "barycenters": centers,
        "threshold": threshold,
        "held_out_accuracy": accuracy,
        "realisations": realisations,
        "seed": seed,
    }
