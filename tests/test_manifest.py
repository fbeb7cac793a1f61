"""Manifests: the shipped files load, and every documented error names its key."""

import math

import pytest

from vecsim.manifest import ManifestError, load_manifest


def test_shipped_manifests(deployer):
    six = load_manifest("deployer6")
    assert len(deployer.configurations) == 3 and len(six.configurations) == 7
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
        (_set(("gyro", "noise_sigma"), -1e-5), r"gyro\.noise_sigma must be >= 0"),
        (_set(("deployment", "order"), ["P1", "P3"]), r"unknown payload\(s\) \['P3'\]"),
        (_set(("simulation", "dt"), 0.3), r"slot_duration 5.0 s is not a whole number"),
        (_set(("thrusters", "pwm_frequency"), 20.0), r"longer than the PWM period"),
        (_set(("payloads", "P1", "size"), [1.0, 1.0]), r"payloads\.P1\.size must be 3 numbers"),
        (_set(("wheels", "rotor_inertia"), 1.0e5), r"inertia minus the wheels' spin-axis inertia"),
    ],
)
def test_bad_manifest_names_the_key(edited, change, message):
    with pytest.raises(ManifestError, match=message):
        edited(change)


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
