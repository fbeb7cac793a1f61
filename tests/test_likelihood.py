"""Multiple-model likelihood: the true configuration without noise, a calibrated statistic with it."""

import math

import numpy as np
import pytest
import torch
from scipy.stats import chi2

from tests.helpers import SEQUENCE, noiseless
from vecsim.identification.likelihood import (
    SHARED_TURN,
    classify_by_likelihood,
    perturbations,
    residual_model,
    simulated_responses,
    whitened,
)
from vecsim.identification.methods import build_method
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.sequence import load_sequence
from vecsim.physics.hardware import draw_spacecraft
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


def test_the_marginal_statistic_is_chi_square_on_hardware_the_manifest_does_not_know():
    """Spacecraft drawn at the manifest's stated [uncertainty]: the likelihood that assumes the
    hardware exact finds the true configuration's statistic too large (some series beyond the
    0.999 quantile, so "unknown"); the one that integrates the deviations out (``marginal``) finds
    it chi-square again, and every series is still its own configuration."""
    manifest = load_manifest("deployer6")
    sequence = load_sequence(SEQUENCE, manifest)
    ratios = {0.0: [], 1.0: []}
    for stage in (0, 3, 6):
        craft = draw_spacecraft(manifest, 6, seed=10 + stage, uncertainty=1.0)
        out = simulate(manifest, stage, sequence, realisations=6, seed=40 + stage, spacecraft=craft)
        name = manifest.configurations[stage].name
        for assumed in ratios:
            results = classify_by_likelihood(
                manifest, sequence, out["t"], out["omega_measured"], uncertainty=assumed
            )
            if assumed:
                assert [r["nearest"] for r in results] == [name] * 6
            ratios[assumed] += [r["distances"][name] / (3 * (len(out["t"]) - 1)) for r in results]
    dims = 3 * (len(out["t"]) - 1)
    quantile = chi2.ppf(0.999, dims) / dims
    assert max(ratios[0.0]) > quantile
    assert 0.95 < np.mean(ratios[1.0]) < 1.05 and max(ratios[1.0]) < quantile, ratios[1.0]


def test_the_limit_told_the_reference_level_is_the_marginal_method():
    """``limit`` integrates out the hardware deviations of the size it is told; at the manifest's
    reference level it answers as ``marginal`` does, and untold (0) as ``likelihood``."""
    manifest = load_manifest("deployer")
    sequence = load_sequence(SEQUENCE, manifest)
    craft = draw_spacecraft(manifest, 3, seed=2, uncertainty=1.0)
    out = simulate(manifest, 1, sequence, realisations=3, seed=8, spacecraft=craft)
    candidates = list(manifest.configurations)

    def answers(name, **told):
        method = build_method(name, None, manifest, sequence, candidates, **told)
        return [r["log_likelihood"] for r in method.identify(out["t"], out["omega_measured"])]

    assert answers("limit", uncertainty=1.0) == answers("marginal")
    assert answers("limit") == answers("likelihood")


def test_error_columns_from_rest_answer_as_each_start_s_own():
    """The error columns are simulated from rest for every start that turns the body by under
    ``SHARED_TURN`` over the sequence: the log-likelihoods stay within a nat of those with the
    columns from each start, and a batch answers as its recordings alone; a start beyond it gets
    its own columns, exactly."""
    manifest = load_manifest("deployer6")
    sequence = load_sequence(SEQUENCE, manifest)
    craft = draw_spacecraft(manifest, 4, seed=3, uncertainty=1.0)
    out = simulate(manifest, 2, sequence, realisations=4, seed=9, spacecraft=craft)
    t, rates = out["t"], torch.as_tensor(out["omega_measured"])
    duration = float(sequence.durations.sum())
    fast = rates + 2 * SHARED_TURN / duration  # turns the body by over 2 SHARED_TURN
    assert (rates[:, 0].norm(dim=-1) * duration < SHARED_TURN).all()

    def answered(rates):
        results = classify_by_likelihood(manifest, sequence, t, rates, uncertainty=1.0)
        return torch.tensor([list(r["log_likelihood"].values()) for r in results], dtype=torch.float64)

    def own_columns(rates):  # every start simulated with its own error columns
        with torch.no_grad():
            responses, _ = simulated_responses(
                manifest, sequence.actions, sequence.durations, manifest.configurations, rates[:, 0],
                uncertainty=1.0,
            )  # fmt: skip
        nominal, D, noise = residual_model(manifest, responses, 1.0)
        quad, logdet = whitened((rates - rates[:, :1])[:, None, 1:].flatten(-2) - nominal, D, noise)
        return -0.5 * (quad + logdet + nominal.shape[-1] * math.log(2 * math.pi))

    shared = answered(rates)
    assert (shared - own_columns(rates)).abs().max() < 1.0
    assert torch.allclose(torch.cat([answered(rates[r : r + 1]) for r in range(4)]), shared, rtol=1e-12)
    assert torch.allclose(answered(fast), own_columns(fast), rtol=1e-12, atol=1e-9)
