"""The baselines run on a small budget and give the documented table columns."""

import json

from eval.baselines import main

COLUMNS = ["method", "best_return", "f1", "thruster_on_time_s", "wheel_energy_j", "steps_used"]


def test_baselines_small_budget(run_dir, capsys):
    args = ["--run", str(run_dir), "--budget-steps", "8", "--population", "2", "--evals", "1", "--json"]
    assert main(args) == 0
    rows = json.loads(capsys.readouterr().out)
    methods = [r["method"] for r in rows]
    assert methods == [
        "random search",
        "cross-entropy",
        "all thrusters full",
        "pitch thruster full",
        "PRBS",
        "3-2-1-1",
        "chirp",
        "null",
        "PPO run",
    ]
    for row in rows:
        assert list(row) == COLUMNS
        assert 0.0 <= row["f1"] <= 1.0 and row["steps_used"] >= 1
    null = rows[methods.index("null")]
    assert null["thruster_on_time_s"] == 0.0 and null["wheel_energy_j"] == 0.0
    assert rows[0]["steps_used"] >= 8  # the searches spend their budget
    for method in ("PRBS", "3-2-1-1"):  # the default budget of 20 s, times each thruster's output error
        assert 0.0 < rows[methods.index(method)]["thruster_on_time_s"] <= 20.0 * 1.1
    assert rows[methods.index("chirp")]["thruster_on_time_s"] == 0.0
    # the four-slot thruster sequence of the fixture fires thrusters, at most 4 slots x 5 s
    assert 0.0 < rows[methods.index("PPO run")]["thruster_on_time_s"] <= 20.0


def test_bad_excitation_flags_are_refused_before_the_searches(run_dir, capsys):
    args = ["--run", str(run_dir), "--budget-steps", "100000", "--excitation-slots", "11"]
    assert main(args) == 2  # at once: the searches' budget is not spent first
    assert "--excitation-slots must be in 1..10" in capsys.readouterr().err
