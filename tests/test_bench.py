"""The benchmark command runs end to end on a tiny size and reports the documented columns."""

import json

from eval.bench.throughput import main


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
