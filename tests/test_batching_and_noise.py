"""Batching is exact, seeds reproduce, noise enters where documented, float32 and device are honoured."""

import numpy as np
import pytest
import torch

from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.sequence import parse_sequence
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.noise import Realisation, draw_realisation, measure_rates, scale_noise
from vecsim.physics.rollout import run_sequence
from vecsim.physics.simulate import simulate

F64 = torch.float64


def mixed_sequence(manifest):
    return parse_sequence(
        [
            {
                "thrusters": [0, 0.7, 0, 0, 0, 0.2],
                "wheels": [1, 0, -0.5, 0],
                "magnetorquers": [1, -1, 0.5],
            },
            {"duration": 2.5, "thrusters": [0.35, 0, 0, 0, 1, 0], "wheels": [0, 0.3, 0, -1]},
        ],
        manifest,
    )


def plant_for(manifest, stages, realisation, dtype=F64, device=None):
    props = [manifest.configuration(s).massprops for s in stages]
    inertia, com = (torch.stack([torch.as_tensor(getattr(p, k)) for p in props]) for k in ("inertia", "com"))
    return Plant.build(manifest, inertia.to(dtype=dtype, device=device), realisation, com=com)


def test_batch_equals_single_calls_to_the_last_bit(deployer):
    stages = [0, 1, 2, 1, 0, 2, 2]
    g = torch.Generator().manual_seed(7)
    realisation = draw_realisation(deployer, (len(stages),), g)
    seq = mixed_sequence(deployer)
    actions = torch.as_tensor(seq.actions)
    plant = plant_for(deployer, stages, realisation)
    _, _, batched, usage = run_sequence(
        plant, initial_state(plant, realisation.omega0), actions, seq.durations, 1
    )
    for b, stage in enumerate(stages):
        part = Realisation(**{k: v[b : b + 1] for k, v in vars(realisation).items()})
        single = plant_for(deployer, [stage], part)
        _, _, alone, usage1 = run_sequence(
            single, initial_state(single, realisation.omega0[b : b + 1]), actions, seq.durations, 1
        )
        for field in batched._fields:
            assert torch.equal(getattr(batched, field)[b], getattr(alone, field)[0]), field
        assert torch.equal(usage.thruster_on_time[b], usage1.thruster_on_time[0])
        assert torch.equal(usage.wheel_energy[b], usage1.wheel_energy[0])


def test_any_leading_batch_shape(deployer):
    """(E, C, R) = environments x configurations x realisations, with per-spacecraft actions."""
    g = torch.Generator().manual_seed(0)
    realisation = draw_realisation(deployer, (2, 3, 4), g)
    plant = Plant.of_configurations(deployer, deployer.configurations, realisation, (2, 3, 4), axis=1)
    seq = mixed_sequence(deployer)
    actions = torch.as_tensor(seq.actions).expand(2, 3, 4, 2, plant.action_size).clone()
    actions[1, :, :, 0, :6] = 0.0  # environment 1 fires no thrusters in slot 0
    _, t, samples, usage = run_sequence(
        plant, initial_state(plant, realisation.omega0), actions, seq.durations, 1
    )
    assert samples.omega.shape == (2, 3, 4, len(t), 3) and len(t) == 76
    assert usage.thruster_on_time[1].sum() < usage.thruster_on_time[0].sum()


def test_same_seed_same_numbers_and_noise_is_per_realisation(deployer):
    seq = mixed_sequence(deployer)
    a = simulate(deployer, 1, seq, realisations=4, seed=11)
    b = simulate(deployer, 1, seq, realisations=4, seed=11)
    c = simulate(deployer, 1, seq, realisations=4, seed=12)
    for key in ("omega_measured", "omega_true", "wheel_speed"):
        assert np.array_equal(a[key], b[key])
    assert not np.array_equal(a["omega_measured"], c["omega_measured"])
    # every realisation differs from the others, and the gyro adds noise of the stated size
    assert np.abs(np.diff(a["omega_true"], axis=0)).max() > 0
    residual = a["omega_measured"] - a["omega_true"]
    residual = residual - residual.mean(axis=1, keepdims=True)  # remove the constant bias
    assert residual.std() == pytest.approx(deployer.gyro.noise_sigma, rel=0.05)
    quiet = simulate(deployer, 1, seq, realisations=2, noise=False)
    assert np.array_equal(quiet["omega_measured"], quiet["omega_true"])
    assert np.array_equal(quiet["omega_true"][0], quiet["omega_true"][1])


def test_noise_scales_and_measurement(deployer):
    g = torch.Generator().manual_seed(5)
    noisy = scale_noise(deployer, sensor=2.0, actuation=3.0)
    assert noisy.gyro.noise_sigma == 2 * deployer.gyro.noise_sigma
    big = draw_realisation(noisy, (20000,), g)
    assert big.thruster_scale.std().item() == pytest.approx(3 * deployer.noise.thruster_scale_sigma, rel=0.05)
    assert big.disturbance_torque.std().item() == pytest.approx(
        3 * deployer.noise.disturbance_torque_sigma, rel=0.05
    )
    assert big.gyro_bias.std().item() == pytest.approx(2 * deployer.gyro.bias_sigma, rel=0.05)
    assert big.omega0.std().item() == pytest.approx(deployer.noise.omega0_sigma, rel=0.05)
    nominal = draw_realisation(deployer, (3,), None)
    assert torch.equal(nominal.thruster_scale, torch.ones(3, 6, dtype=F64)) and not nominal.omega0.any()
    rates = torch.zeros(3, 5, 3, dtype=F64)
    assert torch.equal(
        measure_rates(rates, torch.ones(3, 3, dtype=F64), 0.1, None), torch.ones(3, 5, 3, dtype=F64)
    )


def test_float32_holds_the_float64_answer(deployer):
    seq = mixed_sequence(deployer)
    a = simulate(deployer, 2, seq, realisations=3, seed=1)
    b = simulate(deployer, 2, seq, realisations=3, seed=1, dtype=torch.float32)
    assert b["omega_true"].dtype == np.float32
    assert np.abs(a["omega_true"] - b["omega_true"]).max() < 1e-5 * np.abs(a["omega_true"]).max()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_matches_cpu(deployer):
    seq = mixed_sequence(deployer)
    cpu = simulate(deployer, 1, seq, realisations=3, seed=2)
    gpu = simulate(deployer, 1, seq, realisations=3, seed=2, device="cuda")
    np.testing.assert_allclose(gpu["omega_true"], cpu["omega_true"], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["deployer", "deployer6-single"])
def test_fused_step_equals_the_eager_step_to_round_off(name):
    """The compiled step (torch.compile) runs the same equations: same rates to 1e-12, whatever
    the batch, and the same numbers again for the same seed; also with thrusters given by
    position, whose torque matrix is per spacecraft."""
    from vecsim.physics.rollout import run_slot

    manifest = load_manifest(name)
    g = torch.Generator().manual_seed(3)
    action = torch.rand(13, generator=g, dtype=F64)
    for batch in (2, 7):
        realisation = draw_realisation(manifest, (batch,), torch.Generator().manual_seed(batch))
        plant = plant_for(manifest, [k % 3 for k in range(batch)], realisation)
        state = initial_state(plant, realisation.omega0)
        eager = run_slot(plant, state, action, 20, 1)
        fused = run_slot(plant, state, action, 20, 1, fused=True)
        again = run_slot(plant, state, action, 20, 1, fused=True)
        torch.testing.assert_close(fused[1].omega, eager[1].omega, rtol=1e-12, atol=1e-18)
        torch.testing.assert_close(fused[2].wheel_energy, eager[2].wheel_energy, rtol=1e-12, atol=1e-12)
        assert torch.equal(fused[1].omega, again[1].omega)
