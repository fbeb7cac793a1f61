"""Multiple-model likelihood: the true configuration without noise, a calibrated statistic with it."""

import numpy as np
import pytest

from tests.helpers import SEQUENCE, noiseless
from vecsim.identification.likelihood import classify_by_likelihood, perturbations
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.sequence import load_sequence
from vecsim.physics.simulate import simulate


@pytest.mark.parametrize("name", ["deployer", "deployer6-single"])
def test_noise_free_telemetry_is_its_own_configuration(name):
    """Nominal actuators and a perfect gyro, the likelihood told so: every configuration is
    itself, with a residual of nothing."""
    manifest = noiseless(load_manifest(name))
    sequence = load_sequence(SEQUENCE, manifest)
    assert [p for p in perturbations(manifest) if p[0] != "omega0"] == []
    for stage, config in enumerate(manifest.configurations):
        out = simulate(manifest, stage, sequence, realisations=1, seed=0, noise=False)
        (result,) = classify_by_likelihood(manifest, sequence, out["t"], out["omega_measured"])
        assert result["configuration"] == config.name
        assert result["distances"][config.name] < 1e-6 * result["threshold"]


def test_the_statistic_of_the_true_configuration_is_chi_square():
    """With the manifest's noise, r^T C^-1 r of the true configuration averages its degrees of
    freedom (3 per gyro sample after the first), and every series is identified."""
    manifest = load_manifest("deployer6")
    sequence = load_sequence(SEQUENCE, manifest)
    ratios = []
    for stage in (0, 3, 6):
        out = simulate(manifest, stage, sequence, realisations=6, seed=40 + stage)
        results = classify_by_likelihood(manifest, sequence, out["t"], out["omega_measured"])
        name = manifest.configurations[stage].name
        assert [r["configuration"] for r in results] == [name] * 6
        ratios += [r["distances"][name] / (3 * (len(out["t"]) - 1)) for r in results]
    assert 0.93 < np.mean(ratios) < 1.07 and max(ratios) < 1.2, ratios


def test_telemetry_of_another_length_is_refused(deployer):
    sequence = load_sequence(SEQUENCE, deployer)
    out = simulate(deployer, 0, sequence, realisations=1, seed=0)
    with pytest.raises(ValueError, match="not the telemetry of this sequence"):
        classify_by_likelihood(deployer, sequence, out["t"][:-5], out["omega_measured"][:, :-5])
