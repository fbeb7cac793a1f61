"""The environment benchmark runs end to end on a tiny size and reports the documented columns."""

import json

from eval.bench.throughput import main


def test_bench_env_reports_both_environments(capsys):
    assert main(["env", "--num-envs", "2", "--steps", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    reference, ours = result["rows"]
    assert reference["env"].startswith("reference") and ours["env"] == "DeployerEnv x2"
    assert ours["env_steps"] == 4 and reference["env_steps"] == 2
    for row in (reference, ours):
        assert row["steps_per_s"] > 0
        fractions = row["simulation_frac"] + row["clustering_frac"] + row["other_frac"]
        assert 0.99 <= fractions <= 1.01 and row["simulation_frac"] > 0 and row["clustering_frac"] > 0
    assert abs(ours["x_reference"] - ours["steps_per_s"] / reference["steps_per_s"]) < 1e-9
