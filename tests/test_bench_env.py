"""The environment benchmark runs end to end on a tiny size and reports the documented columns."""

import json

from eval.bench.cli import main


def test_bench_env_reports_both_environments_and_both_modes(capsys):
    assert main(["env", "--num-envs", "2", "--steps", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    reference, exact, incremental = result["rows"]
    assert result["manifest"] == "deployer" and reference["env"].startswith("reference")
    assert (exact["env"], exact["mode"]) == ("DeployerEnv x2 exact", "exact")
    assert (incremental["env"], incremental["mode"]) == ("DeployerEnv x2 incremental", "incremental")
    assert exact["env_steps"] == 4 and reference["env_steps"] == 2
    for row in (reference, exact, incremental):
        assert row["steps_per_s"] > 0
        fractions = row["simulation_frac"] + row["clustering_frac"] + row["other_frac"]
        assert 0.99 <= fractions <= 1.01 and row["simulation_frac"] > 0 and row["clustering_frac"] > 0
    assert abs(exact["x_reference"] - exact["steps_per_s"] / reference["steps_per_s"]) < 1e-9


def test_bench_env_on_another_manifest(capsys):
    args = ["env", "--num-envs", "1", "--steps", "1", "--manifest", "deployer6", "--modes", "incremental"]
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["manifest"] == "deployer6" and [r["mode"] for r in result["rows"]] == [
        "exact",
        "incremental",
    ]
