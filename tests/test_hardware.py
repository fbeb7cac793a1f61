"""vecsim.physics.hardware: a spacecraft as built, drawn once, kept through its configurations."""

import dataclasses
import math
import tomllib

import numpy as np
import pytest
import torch

from tests.helpers import SEQUENCE
from vecsim.inputs.manifest import load_manifest, resolve_config_path
from vecsim.inputs.massprops import Box, Cylinder, composite
from vecsim.inputs.sequence import load_sequence
from vecsim.physics.hardware import (
    draw_spacecraft,
    gyro_reading,
    massprops_as_built,
    rotate,
    thrusters_as_built,
)
from vecsim.physics.noise import draw_realisation
from vecsim.physics.simulate import simulate


def test_reference_level_and_its_sources_are_the_manifests_default():
    known = load_manifest("deployer6").uncertainty
    assert known.bus_inertia_sigma == 0.01 and known.gyro_scale_sigma == 1e-4
    assert math.degrees(known.thruster_tilt_sigma) == pytest.approx(0.25)
    assert load_manifest("deployer6").bus.mass == 10000.0


def test_same_seed_same_spacecraft_and_deviations_in_proportion():
    manifest = load_manifest("deployer6")
    one, two, zero = (draw_spacecraft(manifest, 4, seed=3, uncertainty=u) for u in (1.0, 2.0, 0.0))
    again = draw_spacecraft(manifest, 4, seed=3, uncertainty=1.0)
    for field in dataclasses.fields(one):
        a, b = getattr(one, field.name), getattr(again, field.name)
        assert torch.equal(a, b)
    assert torch.equal(one.thruster_scale, zero.thruster_scale)  # output errors: the [noise] section's
    torch.testing.assert_close(two.thruster_rotation, 2.0 * one.thruster_rotation, rtol=0, atol=0)
    assert not zero.bus_inertia_error.any() and not zero.thruster_rotation.any()
    # the deviations have the sizes the section gives (4,000 spacecraft)
    many = draw_spacecraft(manifest, 4000, seed=0)
    moments = torch.as_tensor(manifest.bus.inertia.diagonal().copy())
    relative = many.bus_inertia_error.diagonal(dim1=-2, dim2=-1) / moments
    assert relative.std().item() == pytest.approx(0.01, rel=0.05)
    assert many.thruster_rotation.std().item() == pytest.approx(math.radians(0.25), rel=0.05)
    assert torch.equal(many.bus_inertia_error, many.bus_inertia_error.transpose(-1, -2))


def test_the_composite_with_the_bus_moved_is_the_composite_of_the_moved_bus():
    """Paper Eqs. 4-6 through the inertia about the origin: the same numbers as composing the
    manifest's bodies with the bus at its moved position and its inertia error added."""
    manifest = load_manifest("deployer6")
    craft = draw_spacecraft(manifest, 3, seed=1, uncertainty=4.0)
    config = manifest.configuration(2)
    inertia, com = massprops_as_built(config, manifest, craft)
    data = tomllib.loads(resolve_config_path("deployer6").read_text())
    bus_table = {k: v for k, v in data["bus"].items() if k != "shape"}
    payloads = [
        Box(name=p, **{k: v for k, v in data["payloads"][p].items() if k != "shape"}) for p in config.aboard
    ]
    for s in range(3):
        moved = Cylinder(name="bus", **{**bus_table, "position": craft.bus_com_offset[s].tolist()})
        expected = composite([moved, *payloads])
        np.testing.assert_allclose(com[s].numpy(), expected.com, rtol=0, atol=1e-12)
        error = craft.bus_inertia_error[s].numpy()
        np.testing.assert_allclose(inertia[s].numpy(), expected.inertia + error, rtol=1e-12, atol=1e-7)


def test_a_tilt_turns_each_couple_and_keeps_its_size():
    manifest = load_manifest("deployer")
    craft = draw_spacecraft(manifest, 5, seed=2, uncertainty=4.0)
    com = torch.zeros(5, 3, dtype=torch.float64)
    torques = thrusters_as_built(manifest, com, craft)  # (5, 3, N)
    nominal = torch.as_tensor(manifest.thrusters.torque)
    np.testing.assert_allclose(
        torques.norm(dim=-2).numpy(), nominal.norm(dim=0).expand(5, -1).numpy(), rtol=1e-12
    )
    cosine = (torques * nominal).sum(-2) / (torques.norm(dim=-2) * nominal.norm(dim=0))
    unit = nominal.T / nominal.T.norm(dim=-1, keepdim=True)  # (N, 3) along each couple
    across = craft.thruster_rotation - (craft.thruster_rotation * unit).sum(-1, keepdim=True) * unit
    # the tilt is the rotation's part across the thrust (to second order in the angle)
    np.testing.assert_allclose(torch.arccos(cosine.clamp(max=1.0)), across.norm(dim=-1), rtol=1e-3)
    v = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    turned = rotate(v, torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=torch.float64))
    np.testing.assert_allclose(turned.numpy(), [[0.0, 1.0, 0.0]], atol=1e-15)


def test_thrusters_by_position_without_deviations_give_the_manifest_torque():
    manifest = load_manifest("deployer6-single")
    assert manifest.thrusters.torque is None
    craft = draw_spacecraft(manifest, 2, seed=0, uncertainty=0.0)
    config = manifest.configuration(1)
    _, com = massprops_as_built(config, manifest, craft)
    torques = thrusters_as_built(manifest, com, craft)
    expected = manifest.thrusters.torque_about(config.massprops.com)
    np.testing.assert_allclose(torques[0].numpy(), expected, rtol=1e-12, atol=1e-9)
    moved = draw_spacecraft(manifest, 2, seed=0, uncertainty=1.0)
    assert moved.thruster_position_offset.abs().max() > 0  # thrusters by position move too


def test_exact_hardware_simulates_as_the_manifest_does():
    """At uncertainty 0, with the recording's own output errors, the spacecraft path gives the
    manifest's response (to rounding: the inertia is recomputed about the origin)."""
    manifest = load_manifest("deployer")
    sequence = load_sequence(SEQUENCE, manifest)
    plain = simulate(manifest, 1, sequence, realisations=3, seed=5)
    drawn = draw_realisation(manifest, (3,), torch.Generator().manual_seed(5))
    craft = draw_spacecraft(manifest, 3, seed=9, uncertainty=0.0)
    scales = ("thruster_scale", "wheel_voltage_scale", "dipole_scale")
    craft = dataclasses.replace(craft, **{k: getattr(drawn, k) for k in scales})
    exact = simulate(manifest, 1, sequence, realisations=3, seed=5, spacecraft=craft)
    scale = np.abs(plain["omega_true"]).max()
    np.testing.assert_allclose(exact["omega_measured"], plain["omega_measured"], rtol=0, atol=1e-9 * scale)
    with pytest.raises(ValueError, match=r"spacecraft holds \(3,\) spacecraft, not \(2,\)"):
        simulate(manifest, 1, sequence, realisations=2, seed=5, spacecraft=craft)


def test_a_spacecraft_keeps_its_hardware_through_its_configurations():
    """Two configurations of the same spacecraft share its thrusters' errors and tilts: 2 s into
    the first slot both recordings hold the same angular momentum (I omega, with each
    configuration's inertia as built), whatever those errors; another spacecraft's does not."""
    manifest = load_manifest("deployer")
    sequence = load_sequence(SEQUENCE, manifest)
    craft = draw_spacecraft(manifest, 2, seed=4, uncertainty=1.0)

    def momentum(stage, seed):
        out = simulate(manifest, stage, sequence, realisations=2, seed=seed, noise=False, spacecraft=craft)
        inertia, _ = massprops_as_built(manifest.configuration(stage), manifest, craft)
        return np.einsum("sij,sj->si", inertia.numpy(), out["omega_true"][:, 20])

    before, after = momentum(0, 0), momentum(2, 1)
    np.testing.assert_allclose(after, before, rtol=1e-3, atol=1e-3 * np.abs(before).max())
    assert np.abs(before[0] - before[1]).max() > 1e-2 * np.abs(before).max()  # two spacecraft, two hardwares
    again = simulate(manifest, 0, sequence, realisations=2, seed=7, noise=False, spacecraft=craft)
    first = simulate(manifest, 0, sequence, realisations=2, seed=0, noise=False, spacecraft=craft)
    np.testing.assert_array_equal(first["omega_true"], again["omega_true"])  # the seed draws only recordings


def test_gyro_reading_is_scale_and_misalignment_times_the_rate():
    manifest = load_manifest("deployer")
    craft = draw_spacecraft(manifest, 2, seed=0, uncertainty=4.0)
    omega = torch.randn(2, 7, 3, dtype=torch.float64)
    expected = torch.einsum("sij,stj->sti", torch.eye(3, dtype=torch.float64) + craft.gyro_error, omega)
    torch.testing.assert_close(gyro_reading(omega, craft), expected)
    assert craft.gyro_error.diagonal(dim1=-2, dim2=-1).abs().max() < 4 * 5 * 1e-4


def test_uncertainty_past_the_limit_is_refused_by_name():
    manifest = load_manifest("deployer")
    with pytest.raises(ValueError, match="--uncertainty must be a finite number >= 0, got -1"):
        draw_spacecraft(manifest, 1, seed=0, uncertainty=-1.0)
    with pytest.raises(ValueError, match="times uncertainty.bus_inertia_sigma 0.01 of deployer is 0.2"):
        draw_spacecraft(manifest, 1, seed=0, uncertainty=20.0)
