"""The tslearn comparison runs end to end on a small case and reports the documented columns."""

import json

from eval.bench.compare_softdtw import kernel_rates, main


def test_compare_random_case(capsys):
    assert (
        main(
            [
                "--cases",
                "random",
                "--max-iter",
                "2",
                "--repeats",
                "1",
                "--no-kernels",
                "--no-episode",
                "--json",
            ]
        )
        == 0
    )
    (row,) = json.loads(capsys.readouterr().out)["cases"]
    assert row["case"] == "random" and row["shape"] == [1, 30, 100, 3]
    assert row["dist_rel_err"] < 1e-10 and row["grad_rel_err"] < 1e-8
    assert abs(row["barycenter_objective_rel_diff"]) < 1e-6
    assert row["min_ari"] == 1.0 and row["max_inertia_rel_diff"] < 1e-2
    assert row["speedup"] == row["tslearn_s"] / row["ours_s"]


def test_table_without_kernels(capsys):
    assert (
        main(["--cases", "random", "--max-iter", "1", "--repeats", "1", "--no-kernels", "--no-episode"]) == 0
    )
    out = capsys.readouterr().out
    assert out.splitlines()[2].startswith("random  1x30x100x3") and "kernel cells/s" not in out


def test_kernel_rates_columns():
    rates = kernel_rates(n_pairs=20, length=10, d=2)
    for key in (
        "tslearn_fwd",
        "tslearn_fwd_bwd",
        "tslearn_kernel_fwd",
        "tslearn_kernel_fwd_bwd",
        "ours_torch_fwd",
    ):
        assert rates[key] > 0


def test_episode_row_on_a_small_episode():
    from eval.bench.compare_softdtw import compare_episode

    row = compare_episode(gamma=1.0, max_iter=3, seed=0, repeats=1, steps=3, n_problems=2)
    assert row["shape"] == [2, 30, 15, 3] and row["steps"] == 3
    assert 0.0 <= row["f1_agreement"] <= 1.0 and 0.0 < row["ours_mean_f1"] <= 1.0
    assert row["speedup"] == row["tslearn_s"] / row["ours_s"]
