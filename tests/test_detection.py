"""eval.detection: a payload heavier than its manifest, and the smallest error the open set flags."""

import json

import pytest

from eval.detection import detection_limits, heavier, main
from eval.excite import main as excite
from vecsim.inputs.manifest import load_manifest


def test_a_heavier_payload_moves_only_the_configurations_that_hold_it():
    manifest = load_manifest("deployer")
    heavy = heavier(manifest, "P2", 100.0)
    masses = [
        (c.massprops.mass, h.massprops.mass) for c, h in zip(manifest.configurations, heavy.configurations)
    ]
    assert [h - c for c, h in masses] == [100.0, 100.0, 0.0]  # P1 goes first, then P2
    assert (
        heavy.configuration(2).massprops.inertia.tolist()
        == manifest.configuration(2).massprops.inertia.tolist()
    )


def test_a_gross_error_is_flagged_and_sets_the_limit(tmp_path, capsys):
    folder = tmp_path / "pitch"
    assert (
        excite(["pitch", "--slots", "1", "--budget-s", "5", "--realisations", "6", "--out", str(folder)]) == 0
    )
    capsys.readouterr()
    argv = ["--run", str(folder), "--series", "3", "--mass-errors", "0,3000", "--methods", "likelihood"]
    assert main([*argv, "--uncertainty", "0", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    exact, gross = found["rows"]
    assert (exact["mass_error_kg"], exact["flagged"], exact["as_own"]) == (0.0, 0.0, 1.0)
    assert gross["flagged"] == 1.0 and found["detection_limit_kg"] == {"likelihood": 3000.0}
    assert main([*argv, "--payload", "P9"]) == 2
    assert "--payload 'P9' is not a payload of deployer (P1, P2)" in capsys.readouterr().err


def test_the_limit_is_the_first_error_flagged_often_enough():
    rows = [
        {"method": "m", "mass_error_kg": e, "flagged": f}
        for e, f in ((0, 0.0), (50, 0.5), (100, 0.96), (200, 1.0))
    ]
    assert detection_limits(rows) == {"m": 100}
    assert detection_limits(rows[:2]) == {"m": None}
    assert detection_limits(rows[::-1]) == {"m": 100}  # the smallest, in any order given
    with pytest.raises(KeyError):
        detection_limits([{"method": "m"}])
