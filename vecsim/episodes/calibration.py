"""The classifier of a fixed actuation sequence, calibrated by simulation.

After training, the run's best sequence is fired at every candidate configuration,
``realisations`` noisy spacecraft each (``sequence_responses``). Since the configuration of each
simulated response is known, each configuration's barycenter is the soft-DTW barycenter of its
own responses (no clustering needed); the open-set threshold and the held-out accuracy come from
as many responses again, drawn with another seed (``calibrate_classifier``).
"""

from __future__ import annotations

import dataclasses

import torch

from vecsim.episodes.core import DeployerCore
from vecsim.identification.classifier import BarycenterClassifier
from vecsim.inputs.limits import MAX_SPACECRAFT
from vecsim.inputs.manifest import Manifest, config_reference
from vecsim.inputs.scenario import Scenario, candidate_stages
from vecsim.inputs.sequence import Sequence, sequence_to_json

HELD_OUT_SEED_OFFSET = 1  # the held-out responses use seed + 1 (eval.robustness reuses them at 1x)


def sequence_responses(
    manifest: Manifest, scenario: Scenario, sequence: Sequence, realisations: int, seed: int
) -> tuple[torch.Tensor, list[str]]:
    """Classifier inputs (C, R, T, 3) of every candidate configuration of the scenario under
    ``sequence``, with ``realisations`` noisy spacecraft each, and the configurations' names."""
    wide = dataclasses.replace(
        scenario, classifier=dataclasses.replace(scenario.classifier, realisations=realisations)
    )
    # environment 0 draws the same noise in any batch; a second one lets the simulator's compiled
    # step for two or more environments serve here (one alone compiles another)
    spacecraft = len(candidate_stages(scenario, manifest)) * realisations
    if 2 * spacecraft > MAX_SPACECRAFT:
        raise ValueError(
            f"{realisations} realisations of every configuration are {spacecraft:,} spacecraft; at most "
            f"{MAX_SPACECRAFT // 2:,} fit in memory here (they are simulated beside as many more)"
        )
    core = DeployerCore(manifest, wide, num_envs=2, seed=seed)
    core.reset()
    for action in sequence.actions:
        core.advance(torch.as_tensor(action)[None].expand(2, -1))
    series = core.series(0)
    names = [c.name for c in core.configurations]
    return series.reshape(core.n_configs, realisations, *series.shape[1:]), names


def calibrate_classifier(
    manifest: Manifest, scenario: Scenario, sequence: Sequence, realisations: int = 20, seed: int = 1
) -> BarycenterClassifier:
    """Barycenters from ``realisations`` responses per configuration (``seed``), threshold and
    held-out accuracy from as many more (``seed + HELD_OUT_SEED_OFFSET``)."""
    train, names = sequence_responses(manifest, scenario, sequence, realisations, seed)
    held_out, _ = sequence_responses(manifest, scenario, sequence, realisations, seed + HELD_OUT_SEED_OFFSET)
    labels = [name for name in names for _ in range(realisations)]
    clf = scenario.classifier
    return BarycenterClassifier.fit(
        train.reshape(-1, *train.shape[2:]), labels,
        gamma=clf.gamma, sample_hz=clf.sample_hz, rate_scale=clf.rate_scale,
        duration=float(sum(sequence.durations)),
        X_held_out=held_out.reshape(-1, *held_out.shape[2:]), y_held_out=labels,
        sequence=sequence_to_json(sequence, manifest),
        calibration={"manifest": config_reference(manifest.source),
                     "scenario": config_reference(scenario.source, "scenario"),
                     "manifest_digest": manifest.digest, "scenario_digest": scenario.digest,
                     "stages": list(candidate_stages(scenario, manifest)), "realisations": realisations,
                     "seed": seed},
    )  # fmt: skip
