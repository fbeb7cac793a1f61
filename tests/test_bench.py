"""The benchmark command runs end to end on a tiny size and reports the documented columns."""

import json

import pytest

from eval.bench.cli import main
from tests.helpers import training_flags


def test_bench_sim_reports_torch_and_numpy_rates(capsys):
    assert (
        main(
            ["sim", "--batches", "1,4", "--numpy-batch", "2", "--seconds", "0.5", "--repeats", "1", "--json"]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["benchmark"] == "sim" and result["dtype"] == "float64" and result["torch_threads"] == 2
    assert result["numpy_sc_s_per_s"] > 0
    assert [row["batch"] for row in result["rows"]] == [1, 4]
    for row in result["rows"]:
        assert row["torch_sc_s_per_s"] > 0
        assert abs(row["speedup_vs_numpy"] - row["torch_sc_s_per_s"] / result["numpy_sc_s_per_s"]) < 1e-9


def test_bench_update_times_each_manifest(capsys):
    assert main(["update", "--manifests", "deployer", "--collectors", "1", "--n-steps", "4", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["manifest"] == "deployer" and row["frames_per_update"] == 64 and len(row["update_s"]) == 1
    assert row["collectors"] == 1
    assert row["frames_per_s"] > 0 and 0.0 <= row["final_f1"] <= 1.0


def test_bench_design_times_the_design_against_the_run(tmp_path, capsys):
    from agents.train import main as train

    run = tmp_path / "run"
    assert train(training_flags(run, num_envs=16, batch_size=8, total_frames=64)) == 0
    capsys.readouterr()
    design = "--max-slots 1 --starts 1 --iterations 2 --realisations 2 --eval-envs 2"
    assert main(["design", "--ppo-run", str(run), "--design-args", design, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["manifest"] == "deployer" and result["scenario"] == "speed" and result["best_update"] == 1
    assert result["design_s"] > 0 and result["update_s"] > 0
    assert result["ratio"] == pytest.approx(result["design_s"] / (result["update_s"] * result["best_update"]))
    assert main(["design", "--ppo-run", str(tmp_path / "nothing")]) == 2
    assert "not a finished training run" in capsys.readouterr().err
    assert main(["design", "--ppo-run", str(run), "--design-args", "--out elsewhere"]) == 2
    assert "--out is set by the benchmark" in capsys.readouterr().err
    assert main(["design", "--ppo-run", str(run), "--design-args", "--starts 0"]) == 2
    assert "not flags of agents.design" in capsys.readouterr().err
