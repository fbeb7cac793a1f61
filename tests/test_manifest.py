"""Manifests: the shipped files load, and every documented error names its key."""

import math
import shutil

import numpy as np
import pytest
import torch

from vecsim.inputs.manifest import ManifestError, config_reference, load_manifest, resolve_config_path
from vecsim.inputs.scenario import load_scenario
from vecsim.physics.dynamics import Plant
from vecsim.physics.noise import draw_realisation


def test_shipped_manifests(deployer):
    six, single = load_manifest("deployer6"), load_manifest("deployer6-single")
    assert len(deployer.configurations) == 3 and len(six.configurations) == 7
    assert len(single.configurations) == 7 and single.n_thrusters == 6 and single.thrusters.torque is None
    # about the empty bus's centre the single thrusters give the couples of deployer6, in another order
    about_bus = single.thrusters.torque_about(single.configurations[6].massprops.com)
    columns = lambda torque: sorted(map(tuple, np.round(torque.T, 9) + 0.0))  # noqa: E731
    assert columns(about_bus) == columns(six.thrusters.torque)
    assert deployer.n_thrusters == 6 and deployer.n_wheels == 4
    assert deployer.simulation.rate_limit == pytest.approx(math.radians(5.0))
    assert six.configurations[6].massprops.mass == 10000.0


def _set(path, value):
    def change(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _drop(path):
    def change(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return change


@pytest.mark.parametrize(
    "change, message",
    [
        (_set(("payloads", "P1", "mass"), -200.0), r"payloads\.P1: mass must be > 0, got -200.0"),
        (_set(("payloads", "P1", "colour"), "red"), r"unknown key payloads\.P1\.colour"),
        (_set(("wheels", "rotor_inertai"), 0.1), r"unknown key wheels\.rotor_inertai"),
        (_set(("spin",), 1), r"unknown key spin"),
        (_drop(("wheels", "resistance")), r"missing required key wheels\.resistance"),
        (_drop(("thrusters",)), r"missing required section \[thrusters\]"),
        (_drop(("payloads", "P2", "position")), r"missing required key payloads\.P2\.position"),
        (_set(("bus", "shape"), "sphere"), r"bus\.shape must be one of"),
        (
            _set(("wheels", "inductance"), "8 mH"),
            r"wheels\.inductance must be a number, got '8 mH'",
        ),
        (_set(("wheels", "resistance"), 0.0), r"wheels\.resistance must be > 0"),
        (
            _set(("thrusters", "torque"), [[1.0, 0.0], [0.0, 1.0]]),
            r"thrusters\.torque must have 3 rows",
        ),
        (
            _set(("thrusters", "torque"), [[1.0, 0.0], [0.0, 1.0], [0.0]]),
            r"thrusters\.torque rows must have one length, got rows of \[2, 2, 1\] numbers",
        ),
        (_set(("gyro", "noise_sigma"), -1e-5), r"gyro\.noise_sigma must be >= 0"),
        (_set(("deployment", "order"), ["P1", "P3"]), r"unknown payload\(s\) \['P3'\]"),
        (_set(("simulation", "dt"), 0.3), r"slot_duration 5.0 s is not a whole number"),
        (_set(("thrusters", "pwm_frequency"), 20.0), r"longer than the PWM period"),
        (_set(("payloads", "P1", "size"), [1.0, 1.0]), r"payloads\.P1\.size must be 3 numbers"),
        (_set(("wheels", "rotor_inertia"), 1.0e5), r"inertia minus the wheels' spin-axis inertia"),
        (_drop(("thrusters", "torque")), r"needs either thrusters\.torque or thrusters\.positions"),
        (_set(("thrusters", "positions"), [[0.0, 0.0, 1.0]]), r"not both and not neither"),
    ],
)
def test_bad_manifest_names_the_key(edited, change, message):
    with pytest.raises(ManifestError, match=message):
        edited(change)


def _single_thrusters(positions, forces):
    def change(data):
        data["thrusters"].pop("torque")
        data["thrusters"].update({"positions": positions, "forces": forces})

    return change


@pytest.mark.parametrize(
    "positions, forces, message",
    [
        ([[0.0, 0.0, 1.0]], None, r"thrusters given by position also need thrusters\.forces"),
        ([[0.0, 0.0, 1.0]], [[0.0, 1.0, 0.0]] * 2, r"positions gives 1 thrusters and thrusters\.forces 2"),
        ([[0.0, 1.0]], [[0.0, 1.0]], r"thrusters\.positions must be a list of 3-vectors"),
        ([[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0]], r"thrusters\.forces of thruster 0 is zero"),
    ],
)  # fmt: skip
def test_bad_thruster_geometry_names_the_key(edited, positions, forces, message):
    def change(data):
        _single_thrusters(positions, [] if forces is None else forces)(data)
        if forces is None:
            data["thrusters"].pop("forces")

    with pytest.raises(ManifestError, match=message):
        edited(change)


def test_a_thruster_given_by_position_turns_about_the_centre_of_mass(edited):
    """Torque (r - com) x F, by hand, for two centres of mass: one 10 N thruster 4.5 m aft of the
    structural origin firing along +z, and a roll thruster on the rim firing along -y."""
    manifest = edited(
        _single_thrusters([[-4.5, 0.0, 0.0], [0.0, 0.0, 1.83]], [[0.0, 0.0, 10.0], [0.0, -10.0, 0.0]])
    )
    assert manifest.n_thrusters == 2 and manifest.thrusters.torque is None
    for com in ([0.0, 0.0, 0.0], [0.6, 0.1, -0.2]):
        cx, cy, cz = com
        # (x, y, z) x (0, 0, 10) = (10 y, -10 x, 0); (x, y, z) x (0, -10, 0) = (10 z, 0, -10 x)
        expected = [[10 * (0.0 - cy), -10 * (-4.5 - cx), 0.0], [10 * (1.83 - cz), 0.0, -10 * (0.0 - cx)]]
        np.testing.assert_allclose(manifest.thrusters.torque_about(com).T, expected, atol=1e-12)
    # every configuration's centre of mass: the plant's per-spacecraft matrix is the same product
    coms = np.stack([c.massprops.com for c in manifest.configurations])
    inertia = torch.stack([torch.as_tensor(c.massprops.inertia) for c in manifest.configurations])
    realisation = draw_realisation(manifest, (len(coms),), None)
    plant = Plant.of_configurations(manifest, manifest.configurations, realisation, (len(coms),), axis=0)
    for k, com in enumerate(coms):
        expected = manifest.thrusters.torque_about(com)
        np.testing.assert_allclose(plant.thruster_matrix[k].numpy(), expected, atol=1e-12)
    assert not np.allclose(plant.thruster_matrix[0].numpy(), plant.thruster_matrix[-1].numpy())  # a cue
    with pytest.raises(ValueError, match="need the centres of mass"):
        Plant.build(manifest, inertia, realisation)


def test_couples_ignore_the_centre_of_mass(deployer):
    """A torque-matrix manifest: the same torques about any centre of mass, as before."""
    for com in ([0.0, 0.0, 0.0], [1.0, -2.0, 3.0]):
        np.testing.assert_array_equal(deployer.thrusters.torque_about(com), deployer.thrusters.torque)


def test_explicit_configuration_sets(edited):
    def change(data):
        data["deployment"] = {
            "configurations": [
                {"name": "before release 2", "aboard": ["P2"]},
                {"name": "after release 2", "aboard": []},
            ]
        }

    manifest = edited(change)
    assert [c.name for c in manifest.configurations] == ["before release 2", "after release 2"]
    assert manifest.configurations[0].massprops.mass == 10200.0


def test_unknown_file_stage_and_bad_toml(tmp_path, deployer):
    with pytest.raises(ManifestError, match="neither a file nor a shipped manifest"):
        load_manifest("no-such-deployer")
    bad = tmp_path / "bad.toml"
    bad.write_text("[bus\nmass = 1")
    with pytest.raises(ManifestError, match="not valid TOML"):
        load_manifest(bad)
    with pytest.raises(ManifestError, match=r"stage 3 does not exist; valid stages are 0\.\.2"):
        deployer.configuration(3)


def test_config_reference_names_shipped_files_and_keeps_other_paths(tmp_path):
    speed = load_scenario("speed").source
    assert config_reference(resolve_config_path("deployer6")) == "deployer6"
    assert config_reference(speed, "scenario") == "speed"
    own = tmp_path / "deployer6.toml"  # a user's copy is not the shipped file, whatever its name
    shutil.copy(resolve_config_path("deployer6"), own)
    assert config_reference(own) == str(own.resolve())
    assert config_reference("deployer6") == "deployer6"  # a name stays a name
    gone = "/elsewhere/configs/deployer6.toml"  # a file that is not here is left as it is
    assert config_reference(gone) == gone
