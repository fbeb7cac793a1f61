"""The baselines run on a small budget and give the documented table columns."""

import json
import shutil

import numpy as np
import pytest

from eval.baselines import main
from vecsim.inputs.scenario import load_scenario

COLUMNS = [
    "method",
    "search_return",
    "return",
    "return_ci95",
    "f1",
    "thruster_on_time_s",
    "wheel_energy_j",
    "slots",
    "search_steps",
]


def test_baselines_small_budget(run_dir, capsys):
    args = [
        "--run",
        str(run_dir),
        "--budget-steps",
        "8",
        "--population",
        "2",
        "--evals",
        "1",
        "--score-envs",
        "3",
        "--json",
    ]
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
        f"run {run_dir}",
    ]
    for row in rows:
        assert list(row) == COLUMNS
        assert 0.0 <= row["f1"] <= 1.0 and 1.0 <= row["slots"] <= 10.0 and row["return_ci95"] >= 0.0
    for row in rows[:2]:  # the searches spend their budget and report their own best score
        assert row["search_steps"] >= 8 and row["search_return"] is not None
    for row in rows[2:]:
        assert row["search_steps"] == 0 and row["search_return"] is None
    null = rows[methods.index("null")]
    assert null["thruster_on_time_s"] == 0.0 and null["wheel_energy_j"] == 0.0
    assert null["slots"] == 10.0  # no actuation identifies nothing: every episode takes every slot
    for method in ("PRBS", "3-2-1-1"):  # the default budget of 20 s, times each thruster's output error
        assert 0.0 < rows[methods.index(method)]["thruster_on_time_s"] <= 20.0 * 1.1
    assert rows[methods.index("chirp")]["thruster_on_time_s"] == 0.0
    # the four-slot thruster sequence of the fixture fires thrusters, at most 4 slots x 5 s
    assert 0.0 < rows[-1]["thruster_on_time_s"] <= 20.0
    # --paired: the same rows, each with its difference from the run on the same environments
    assert main([*args, "--paired"]) == 0
    paired_rows = json.loads(capsys.readouterr().out)
    for row, plain in zip(paired_rows, rows, strict=True):
        assert {k: row[k] for k in COLUMNS} == plain
        assert row["diff"] == pytest.approx(row["return"] - rows[-1]["return"])
    assert paired_rows[-1]["diff"] == 0.0 and paired_rows[-1]["p_ttest"] == 1.0


def test_bad_excitation_flags_are_refused_before_the_searches(run_dir, capsys):
    args = ["--run", str(run_dir), "--budget-steps", "100000", "--excitation-slots", "11"]
    assert main(args) == 2  # at once: the searches' budget is not spent first
    assert "--excitation-slots must be in 1..10" in capsys.readouterr().err


def test_runs_of_another_scenario_are_refused_by_name(run_dir, tmp_path, capsys):
    other = tmp_path / "fuel-run"
    shutil.copytree(run_dir, other, ignore=shutil.ignore_patterns("fuel-run"))
    config = json.loads((other / "config.json").read_text())
    config.update(scenario="fuel", scenario_digest=load_scenario("fuel").digest)
    (other / "config.json").write_text(json.dumps(config))
    assert main(["--run", str(run_dir), "--run", str(other)]) == 2
    assert f"the runs {run_dir} and {other} differ in scenario" in capsys.readouterr().err


def test_paired_comparison_on_the_same_environments():
    """Differences per environment: a method better on every environment is shown so by both
    tests; one equal to the reference has a zero difference and p = 1."""
    from scipy import stats

    from eval.baselines import paired

    reference = np.array([-1.0, -2.0, -1.5, -3.0, -0.5, -2.5, -1.0, -2.0])
    better = reference + np.array([0.2, 0.1, 0.3, 0.2, 0.1, 0.4, 0.2, 0.3])
    result = paired(better, reference)
    assert result["diff"] == pytest.approx(0.225)
    assert result["p_ttest"] == pytest.approx(stats.ttest_rel(better, reference).pvalue)
    assert result["p_sign"] == pytest.approx(2 / 2**8)  # all 8 of 8 above: two-sided exact
    assert result["diff"] - result["diff_ci95"] > 0
    assert paired(reference, reference) == {"diff": 0.0, "diff_ci95": 0.0, "p_ttest": 1.0, "p_sign": 1.0}
