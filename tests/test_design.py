"""Sequence design by gradient: exact gradients, an objective that rises, files that round-trip."""

import json

import pytest
import torch

from agents.design import main
from agents.gradient_design import DesignProblem, bounded, within_budget
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.scenario import load_scenario


@pytest.mark.parametrize(
    "distance, uncertainty", [("softdtw", 0.0), ("euclidean", 0.0), ("likelihood", 0.0), ("likelihood", 1.0)]
)
def test_gradients_match_central_differences_through_every_actuator(deployer, distance, uncertainty):
    """Double precision, one slot: d J / d u of a thruster duty (between PWM kinks), a wheel
    voltage and a rod dipole equal central differences, with every distance, and through the
    hardware deviations' columns of the likelihood's covariance."""
    problem = DesignProblem.build(
        deployer,
        load_scenario("speed"),
        2,
        seed=0,
        smoothing=0.005,
        distance=distance,
        uncertainty=uncertainty,
    )
    layout = ActionLayout.of(deployer)
    low, high = layout.bounds()
    target = torch.full((1, layout.size), 0.5, dtype=torch.float64)
    target[0, layout.thrusters] = torch.tensor([0.3, 0.7, 0.5, 0.1, 0.9, 0.3])  # off the kinks at 0.2 k
    target[0, layout.wheels] = torch.tensor([0.6, 0.3, 0.8, 0.45])
    u = torch.logit(target).requires_grad_()
    problem.objective(bounded(u, low, high)).backward()
    for k in (1, layout.wheels.start + 2, layout.magnetorquers.start + 1):
        h = 1e-5
        with torch.no_grad():
            up, down = u.clone(), u.clone()
            up[0, k] += h
            down[0, k] -= h
            fd = (problem.objective(bounded(up, low, high)) - problem.objective(bounded(down, low, high))) / (
                2 * h
            )
        assert u.grad[0, k].item() == pytest.approx(fd.item(), rel=1e-5, abs=1e-9), k
    if uncertainty:  # hardware that may differ from the manifest brings the configurations closer
        exact = DesignProblem.build(deployer, load_scenario("speed"), 2, 0, 0.005, "likelihood")
        actions = bounded(u.detach(), low, high)
        near, far = problem.likelihood_distances(actions)[0], exact.likelihood_distances(actions)[0]
        off = ~torch.eye(len(near), dtype=torch.bool)
        assert (near[off] < far[off]).all()


@pytest.mark.slow
def test_a_small_design_identifies_and_its_files_round_trip(deployer, tmp_path, capsys):
    from eval.identify import main as identify
    from vecsim.physics.simulate import main as simulate

    out = tmp_path / "design"
    args = ["--max-slots", "1", "--starts", "1", "--iterations", "40", "--no-progress", "--out", str(out)]
    assert main(args) == 0
    assert "designed 1 sequences" in capsys.readouterr().out
    rows = (out / "design.csv").read_text().splitlines()[1:]
    for row in rows:  # the objective rose on every start
        first, last = (float(v) for v in row.split(",")[2:4])
        assert last > first
    summary = json.loads((out / "summary.json").read_text())
    # it identifies all 32 fresh environments (one of them after a second, empty slot of observation)
    assert summary["f1"] == 1.0 and summary["best_slots_designed"] == 1 and summary["slots"] <= 2
    assert summary["arguments"]["max_slots"] == 1 and summary["arguments"]["out"] == str(out)
    slots = json.loads((out / "best_sequence.json").read_text())
    for slot in slots:  # within the bounds, exactly
        for name, (_, lo, hi) in ActionLayout.of(deployer).groups().items():
            assert all(lo <= v <= hi for v in slot[name])
    telemetry = tmp_path / "t.npz"
    assert simulate(["--manifest", "deployer", "--stage", "2", "--sequence", str(out / "best_sequence.json"),
                     "--realisations", "1", "--seed", "4", "--out", str(telemetry)]) == 0  # fmt: skip
    capsys.readouterr()
    assert identify(["classify", "--run", str(out), "--telemetry", str(telemetry), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["configuration"] == deployer.configurations[2].name


def test_bad_arguments_are_refused(tmp_path, capsys):
    assert main(["--max-slots", "20", "--out", str(tmp_path / "x")]) == 2
    assert "--max-slots 20 is more than the manifest's max_slots 10" in capsys.readouterr().err
    assert main(["--min-slots", "3", "--max-slots", "2", "--out", str(tmp_path / "x")]) == 2
    assert "--min-slots 3 is more than --max-slots 2" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--starts", "0", "--out", str(tmp_path / "x")])
    assert "argument --starts:" in capsys.readouterr().err
    assert main(["--scenario", "nosuch", "--out", str(tmp_path / "x")]) == 2
    assert "nosuch" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--budget-s", "-1", "--out", str(tmp_path / "x")])
    assert "argument --budget-s:" in capsys.readouterr().err


def test_the_budget_holds_in_the_simulated_on_time(deployer):
    """``within_budget`` scales every thruster duty by one factor to the budget (T s at full output
    over the sequence, all thrusters) and leaves wheels, rods and a sequence within it as they are;
    the simulated on-time of the scaled sequence is at most T."""
    from vecsim.inputs.sequence import Sequence
    from vecsim.physics.simulate import simulate

    layout = ActionLayout.of(deployer)
    low, high = layout.bounds()
    u = torch.randn(3, layout.size, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    actions = bounded(u, low, high)
    slot = deployer.simulation.slot_duration
    full = float(actions[:, layout.thrusters].sum()) * slot
    scaled = within_budget(actions, deployer, 0.25 * full)
    ratio = scaled[:, layout.thrusters] / actions[:, layout.thrusters]
    torch.testing.assert_close(ratio, torch.full_like(ratio, 0.25))
    assert torch.equal(scaled[:, layout.thrusters.stop :], actions[:, layout.thrusters.stop :])
    assert torch.equal(within_budget(actions, deployer, 2 * full), actions)
    assert within_budget(actions, deployer, None) is actions
    sequence = Sequence(actions=scaled.numpy(), durations=[slot] * 3)
    out = simulate(deployer, 0, sequence, realisations=2, seed=0)
    assert float(out["thruster_on_time"].sum(-1).max()) <= 0.25 * full + 1e-9


def test_a_start_from_a_given_sequence_begins_at_its_objective(deployer, tmp_path, capsys):
    """``optimise`` from given actions starts at their objective (within the margin kept from the
    bounds); ``--init`` refuses a sequence whose slots are not the manifest's."""
    from agents.gradient_design import optimise

    problem = DesignProblem.build(deployer, load_scenario("speed"), 2, seed=0, smoothing=0.005)
    layout = ActionLayout.of(deployer)
    start = torch.zeros(1, layout.size, dtype=torch.float64)
    start[0, 1] = 1.0  # the +pitch thruster at full duty, everything else off
    with torch.no_grad():
        expected = problem.objective(start).item()
    _, first, _ = optimise(problem, 1, 1, 0.2, torch.Generator().manual_seed(0), start=start)
    assert first == pytest.approx(expected, rel=1e-2)
    bad = tmp_path / "long.json"
    slot = {"duration": 7.5, "thrusters": [0.0] * 6, "wheels": [0.0] * 4, "magnetorquers": [0.0] * 3}
    bad.write_text(json.dumps([slot]))
    assert main(["--init", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "slot 0 lasts 7.5 s; the designed slots last 5 s" in capsys.readouterr().err
