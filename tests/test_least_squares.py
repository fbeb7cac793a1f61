"""Least-squares inertia estimation: exact without noise, honest 1-sigma, the open set."""

import tomllib

import numpy as np
import pytest
import torch

from tests.helpers import SEQUENCE, noiseless
from vecsim.identification.least_squares import (
    classify_telemetry,
    estimate_inertia,
    inertia_matrix,
    inertia_operator,
    inertia_parameters,
    window_weights,
)
from vecsim.inputs.manifest import load_manifest, parse_manifest, resolve_config_path
from vecsim.inputs.sequence import Sequence, load_sequence
from vecsim.physics.hardware import draw_spacecraft
from vecsim.physics.simulate import simulate


def mixed_sequence(manifest, slots=4, seed=0) -> Sequence:
    """Thrusters, wheels and magnetorquers all commanded, at random within their bounds."""
    rng = np.random.default_rng(seed)
    n, m = manifest.n_thrusters, manifest.n_wheels
    actions = np.concatenate(
        [rng.uniform(0, 1, (slots, n)), rng.uniform(-1, 1, (slots, m)), rng.uniform(-1, 1, (slots, 3))], 1
    )
    return Sequence(actions=actions, durations=np.full(slots, manifest.simulation.slot_duration))


def test_the_inertia_operator_is_the_matrix_product():
    p = torch.tensor([[10.0, 20.0, 30.0, 1.0, -2.0, 3.0]], dtype=torch.float64)
    v = torch.tensor([[0.3, -0.5, 0.7]], dtype=torch.float64)
    torch.testing.assert_close(inertia_operator(v) @ p[0], (inertia_matrix(p) @ v[..., None])[..., 0])
    assert np.allclose(inertia_parameters(inertia_matrix(p)[0].numpy()), p[0].numpy())


def test_window_weights_difference_adjacent_means():
    """Summed over the interval differences, the weights give mean(window k+1) - mean(window k)."""
    w = torch.randn(1 + 12, dtype=torch.float64)
    weights = window_weights(12, 3)
    means = w[1:].reshape(4, 3).mean(-1)
    torch.testing.assert_close(weights @ (w[1:] - w[:-1]), means[1:] - means[:-1])


@pytest.mark.parametrize("name", ["deployer", "deployer6-single"])
def test_exact_on_noise_free_data(name):
    """Without noise (and an estimator told so) the estimate is the configuration's inertia; for
    thrusters by position, about the configuration's own centre of mass."""
    manifest = noiseless(load_manifest(name))
    sequence = mixed_sequence(manifest)
    for stage in (0, len(manifest.configurations) - 1):
        out = simulate(manifest, stage, sequence, realisations=2, seed=stage, noise=False)
        fit = estimate_inertia(manifest, sequence, out["t"], out["omega_measured"], out["wheel_speed"],
                               com=out["com"])  # fmt: skip
        truth = inertia_parameters(out["inertia"])
        assert np.abs(fit.parameters.numpy() - truth).max() < 1e-6 * truth.max()


@pytest.mark.parametrize("name", ["deployer", "deployer6"])
def test_the_stated_one_sigma_covers_the_error(name):
    """Over many seeds and every configuration, the error is within 1 sigma about 68% of the time
    and within 2 sigma about 95% (Gaussian): the covariance is honest, neither hiding the actuation
    errors nor the noise in the regressors."""
    manifest = load_manifest(name)
    sequence = mixed_sequence(manifest)
    z, right = [], []
    for stage, config in enumerate(manifest.configurations):
        out = simulate(manifest, stage, sequence, realisations=16, seed=10 + stage)
        fit = estimate_inertia(manifest, sequence, out["t"], out["omega_measured"], out["wheel_speed"])
        z.append((fit.parameters.numpy() - inertia_parameters(out["inertia"])) / fit.sigma.numpy())
        result = classify_telemetry(manifest, sequence, out["t"], out["omega_measured"], out["wheel_speed"])
        right += [r["configuration"] == config.name for r in result]
    z = np.abs(np.concatenate(z))
    assert 0.55 <= (z < 1).mean() <= 0.80 and (z < 2).mean() >= 0.90, ((z < 1).mean(), (z < 2).mean())
    assert np.mean(right) >= 0.9


def test_an_off_manifest_payload_is_unknown(deployer):
    """P2 weighs 400 kg instead of 200 kg: no configuration's inertia is within the chi-square bound."""
    data = tomllib.loads(resolve_config_path("deployer").read_text())
    data["payloads"]["P2"]["mass"] = 400.0
    heavy = parse_manifest(data, source="heavy.toml")
    sequence = load_sequence(SEQUENCE, deployer)
    out = simulate(heavy, 0, sequence, realisations=8, seed=3)
    for r in classify_telemetry(deployer, sequence, out["t"], out["omega_measured"], out["wheel_speed"]):
        assert r["configuration"] == "unknown" and min(r["distances"].values()) > r["threshold"]
    out = simulate(deployer, 0, sequence, realisations=8, seed=3)
    results = classify_telemetry(deployer, sequence, out["t"], out["omega_measured"], out["wheel_speed"])
    assert [r["configuration"] for r in results] == [deployer.configurations[0].name] * 8


def test_telemetry_off_the_gyro_clock_is_refused(deployer):
    sequence = load_sequence(SEQUENCE, deployer)
    out = simulate(deployer, 0, sequence, realisations=1, seed=0)
    with pytest.raises(ValueError, match="sampled every 0.1 s"):
        estimate_inertia(deployer, sequence, out["t"] * 1.5, out["omega_measured"], out["wheel_speed"])


def test_float32_and_jittered_timestamps_give_the_same_estimate(deployer):
    """Flight logs store time in float32 or with clock jitter: within a thousandth of a step the
    samples are the gyro's, and the estimate is the one from exact times; beyond it, refused."""
    sequence = load_sequence(SEQUENCE, deployer)
    out = simulate(deployer, 0, sequence, realisations=2, seed=0)
    t = out["t"]
    jitter = np.random.default_rng(0).uniform(-4e-5, 4e-5, t.shape)  # 0.4 ms: 4e-4 of the 0.1 s step
    exact = estimate_inertia(deployer, sequence, t, out["omega_measured"], out["wheel_speed"])
    for times in (t.astype(np.float32), t + jitter):
        fit = estimate_inertia(deployer, sequence, times, out["omega_measured"], out["wheel_speed"])
        assert torch.equal(fit.inertia, exact.inertia)
    drift = t * (1 + 2e-5)  # each step within bounds, but sample 200 is 4e-4 s, 0.004 steps, late
    nan = np.where(np.arange(len(t)) == 7, np.nan, t)
    for times, sample in ((t + 10 * jitter, ""), (drift, "sample 51 "), (nan, "sample 7 is at nan")):
        refusal = f"every 0.1 s .the manifest.s gyro., within 0.001 of a step; {sample}"
        with pytest.raises(ValueError, match=refusal):
            estimate_inertia(deployer, sequence, times, out["omega_measured"], out["wheel_speed"])


def test_a_reordered_subset_of_configurations_keeps_each_name_with_its_inertia(deployer):
    sequence = load_sequence(SEQUENCE, deployer)
    out = simulate(deployer, 2, sequence, realisations=3, seed=1)
    subset = [deployer.configurations[2], deployer.configurations[0]]
    results = classify_telemetry(deployer, sequence, out["t"], out["omega_measured"], out["wheel_speed"],
                                 configurations=subset)  # fmt: skip
    assert [r["nearest"] for r in results] == [deployer.configurations[2].name] * 3
    assert list(results[0]["distances"]) == [c.name for c in subset]


def test_allowing_for_the_hardware_the_estimate_finds_its_configuration_again():
    """Spacecraft built 2x off the reference level (bus inertia and centre of mass, thruster
    tilts): least squares that assumes the manifest exact misses a third of them, its own
    configuration at a Mahalanobis^2 in the hundreds; told the level (the tilts estimated, the
    bus's errors in each candidate's covariance) it finds every one, at about its 6 degrees of
    freedom."""
    manifest = load_manifest("deployer")
    sequence = load_sequence(SEQUENCE, manifest)
    craft = draw_spacecraft(manifest, 8, seed=3, uncertainty=2.0)
    right, own = {0.0: 0, 2.0: 0}, {0.0: [], 2.0: []}
    for stage, config in enumerate(manifest.configurations):
        out = simulate(manifest, stage, sequence, 8, seed=20 + stage, spacecraft=craft)
        for allowed in right:
            results = classify_telemetry(
                manifest, sequence, out["t"], out["omega_measured"], out["wheel_speed"], uncertainty=allowed
            )
            right[allowed] += sum(r["nearest"] == config.name for r in results)
            own[allowed] += [r["distances"][config.name] for r in results]
    assert right[0.0] < 20 and np.mean(own[0.0]) > 100
    assert right[2.0] == 24 and 3 < np.mean(own[2.0]) < 9
