"""Sequence files and the simulation command: documented errors, outputs, round trip."""

import json

import numpy as np
import pytest

from tests import helpers
from vecsim.inputs.sequence import SequenceError, load_sequence, parse_sequence, sequence_to_json
from vecsim.physics.simulate import main

SEQUENCE = str(helpers.SEQUENCE)
STAGE0 = ["--manifest", "deployer", "--stage", "0", "--sequence", SEQUENCE]


@pytest.mark.parametrize(
    "slots, message",
    [
        ([], "non-empty JSON list"),
        (
            [{"thrusters": [1, 0, 0, 0, 0]}],
            r"slot 0, field 'thrusters': expected 6 values, got 5 values",
        ),
        (
            [{}, {"wheels": [0, 0, 1.5, 0]}],
            r"slot 1, field 'wheels'\[2\]: 1.5 is outside \[-1, 1\]",
        ),
        (
            [{"thrusters": [0, 0, 0, 0, 0, -0.1]}],
            r"slot 0, field 'thrusters'\[5\]: -0.1 is outside \[0, 1\]",
        ),
        (
            [{"magnetorquers": [0, float("nan"), 0]}],
            r"slot 0, field 'magnetorquers'\[1\]: not a finite number",
        ),
        (
            [{"duration": 5.05}],
            r"slot 0, field 'duration': 5.05 s is not a whole number of 0.1 s steps",
        ),
        ([{"duration": -1}], r"slot 0, field 'duration': must be a positive number"),
        ([{"thruster": [0] * 6}], r"slot 0: unknown field 'thruster'"),
        ([{"wheels": "full"}], r"slot 0, field 'wheels': expected 4 values, got 'full'"),
        (["fire"], r"slot 0: must be an object"),
    ],
)
def test_bad_sequences_name_slot_and_field(deployer, slots, message):
    with pytest.raises(SequenceError, match=message):
        parse_sequence(slots, deployer)


def test_sequence_round_trip_and_nan_from_a_file(tmp_path, deployer):
    seq = load_sequence(SEQUENCE, deployer)
    assert seq.actions.shape == (4, 13) and list(seq.durations) == [5.0] * 4
    again = parse_sequence(json.loads(json.dumps(sequence_to_json(seq, deployer))), deployer)
    assert np.array_equal(again.actions, seq.actions)
    path = tmp_path / "nan.json"
    path.write_text('[{"thrusters": [NaN, 0, 0, 0, 0, 0]}]')
    with pytest.raises(SequenceError, match="nan.json: not valid JSON: NaN is not a number in strict JSON"):
        load_sequence(path, deployer)


def test_simulate_command_writes_the_documented_npz(tmp_path, capsys):
    out, png = tmp_path / "run.npz", tmp_path / "run.png"
    args = [
        "--manifest",
        "deployer",
        "--stage",
        "1",
        "--sequence",
        SEQUENCE,
        "--realisations",
        "3",
        "--seed",
        "4",
    ]
    assert main(args + ["--out", str(out), "--plot", str(png)]) == 0
    assert "P1 deployed, P2 aboard" in capsys.readouterr().out
    data = np.load(out)
    assert data["t"].shape == (201,) and data["t"][-1] == pytest.approx(20.0)
    for key, shape in [
        ("omega_measured", (3, 201, 3)),
        ("omega_true", (3, 201, 3)),
        ("quaternion", (3, 201, 4)),
        ("wheel_speed", (3, 201, 4)),
        ("wheel_current", (3, 201, 4)),
        ("inertia", (3, 3)),
        ("com", (3,)),
    ]:
        assert data[key].shape == shape, key
    assert png.stat().st_size > 10_000
    # --omega0 and --no-noise: a nominal run from the given rate
    assert main(args + ["--out", str(out), "--overwrite", "--no-noise", "--omega0", "0.001,0,0"]) == 0
    data = np.load(out)
    np.testing.assert_allclose(data["omega_true"][:, 0], [[0.001, 0.0, 0.0]] * 3, atol=1e-15)


@pytest.mark.parametrize(
    "extra, message",
    [
        (
            ["--manifest", "nowhere.toml", "--stage", "0", "--sequence", SEQUENCE],
            "neither a file nor a shipped manifest",
        ),
        (
            ["--manifest", "deployer", "--stage", "5", "--sequence", SEQUENCE],
            "stage 5 does not exist",
        ),
    ],
)
def test_simulate_command_errors(tmp_path, capsys, extra, message):
    assert main(extra + ["--out", str(tmp_path / "x.npz")]) == 2
    assert message in capsys.readouterr().err


def test_simulate_help_and_bad_omega0(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "--realisations" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(STAGE0 + ["--out", "x.npz", "--omega0", "1,2"])
    assert "--omega0 must be 3 finite numbers" in capsys.readouterr().err


def test_file_names_up_to_the_system_limit_are_written_and_longer_ones_refused(tmp_path, capsys):
    """A 250-byte name is legal, so its temporary file must be too; a 300-byte one is refused by
    the flag before any work, not by a traceback from the system."""
    long = tmp_path / ("x" * 250 + ".npz")
    assert main(STAGE0 + ["--realisations", "1", "--out", str(long)]) == 0
    assert long.is_file() and sorted(p.name for p in tmp_path.iterdir()) == [long.name]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(STAGE0 + ["--out", str(tmp_path / ("x" * 300 + ".npz"))])
    assert "a file name of 304 bytes; at most 255" in capsys.readouterr().err


def test_flags_read_ascii_digits_only(capsys):
    """int() reads other scripts' digits (Arabic-Indic, full-width): a flag means 0-9."""
    for digits in ("\u0661\u0660", "\uff14"):
        with pytest.raises(SystemExit):
            main(STAGE0 + ["--out", "x.npz", "--realisations", digits])
        assert "must be an integer" in capsys.readouterr().err
