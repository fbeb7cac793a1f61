"""Standard excitations: slot counts, bounds and the propellant budget; the folder they write."""

import json

import numpy as np
import pytest

from eval.excite import main
from vecsim.identification.excitations import KINDS, excitation, nominal_on_time, prbs_bits
from vecsim.inputs.action import ActionLayout, thruster_about
from vecsim.inputs.manifest import load_manifest
from vecsim.physics.simulate import simulate


@pytest.mark.parametrize("name", ["deployer", "deployer6", "deployer6-single"])
@pytest.mark.parametrize("kind", KINDS)
def test_slots_bounds_and_budget_hold(name, kind):
    manifest = load_manifest(name)
    layout = ActionLayout.of(manifest)
    low, high = (b.numpy() for b in layout.bounds())
    budgets = (5.0, 40.0) if kind in ("3211", "pitch") else (0.0, 5.0, 40.0)  # these need thrusters
    for slots in (1, 3, manifest.simulation.max_slots):
        for budget in budgets:
            sequence = excitation(kind, manifest, slots, budget)
            assert len(sequence) == slots and sequence.actions.shape == (slots, layout.size)
            assert (sequence.actions >= low).all() and (sequence.actions <= high).all()
            assert np.allclose(sequence.durations, manifest.simulation.slot_duration)
            assert nominal_on_time(manifest, sequence) <= budget + 1e-9
    out = simulate(manifest, 0, sequence, realisations=1, seed=0, noise=False)  # the longest, most fuel
    assert out["thruster_on_time"].sum() <= budgets[-1] + 1e-6  # as simulated, with the valve lag
    if kind != "chirp":  # the budget is spent where the pattern fires: all of it when it is small
        assert nominal_on_time(manifest, excitation(kind, manifest, 5, 5.0)) == pytest.approx(5.0)


def test_the_patterns_are_the_named_ones(deployer):
    layout = ActionLayout.of(deployer)
    bits = prbs_bits(127 * 2, 1, 0)[:, 0]
    assert bits[:127].sum() == 64 and np.array_equal(bits[:127], bits[127:])  # maximal length: period 127
    multistep = excitation("3211", deployer, 8, budget_s=70.0)
    plus, minus = thruster_about(deployer, "+y"), thruster_about(deployer, "-y")
    duties = multistep.actions[:, layout.thrusters]
    assert list(duties[:, plus] > 0) == [True, True, True, False, False, True, False, False]
    assert list(duties[:, minus] > 0) == [False, False, False, True, True, False, True, False]
    pitch = excitation("pitch", deployer, 2, budget_s=10.0).actions[:, layout.thrusters]
    assert (pitch[:, plus] == 1.0).all() and pitch.sum() == 2.0
    chirp = excitation("chirp", deployer, 6)
    assert not chirp.actions[:, layout.thrusters].any() and np.abs(chirp.actions[:, layout.wheels]).max() <= 1


def test_bad_arguments_are_refused_by_name(deployer):
    with pytest.raises(ValueError, match="excitation must be one of"):
        excitation("sine", deployer, 3)
    with pytest.raises(ValueError, match="--slots must be in 1..10"):
        excitation("prbs", deployer, 11)
    with pytest.raises(ValueError, match="3211 fires thrusters: give it a thruster on-time budget"):
        excitation("3211", deployer, 5)
    with pytest.raises(ValueError, match="less than one slot of the shortest pulse"):
        excitation("prbs", deployer, 10, budget_s=1e-4)


def test_the_folder_reads_like_a_run(deployer, tmp_path, capsys):
    from eval.identify import main as identify

    out = tmp_path / "prbs"
    assert main(["prbs", "--slots", "4", "--budget-s", "20", "--realisations", "6", "--out", str(out)]) == 0
    assert "prbs: 4 slots, thruster on-time" in capsys.readouterr().out
    np.savez(tmp_path / "t.npz", **simulate(deployer, 1, excitation("prbs", deployer, 4, 20.0), 1, seed=9))
    assert identify(["classify", "--run", str(out), "--telemetry", str(tmp_path / "t.npz"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["configuration"] == deployer.configurations[1].name
    assert main(["prbs", "--slots", "40", "--out", str(tmp_path / "x")]) == 2
    assert "--slots must be in 1..10" in capsys.readouterr().err
    assert main(["prbs", "--out", str(tmp_path / "x")]) == 2
    assert "prbs needs --slots" in capsys.readouterr().err
    assert (
        main(
            [
                "file",
                "--sequence",
                str(out / "best_sequence.json"),
                "--slots",
                "3",
                "--out",
                str(tmp_path / "y"),
            ]
        )
        == 2
    )
    assert "--slots and --budget-s do not apply" in capsys.readouterr().err
    assert main(["file", "--sequence", str(out / "best_sequence.json"), "--realisations", "4",
                 "--out", str(tmp_path / "copy")]) == 0  # fmt: skip
    assert (tmp_path / "copy" / "best_sequence.json").read_text() == (out / "best_sequence.json").read_text()
