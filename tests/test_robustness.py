"""Robustness sweep: documented CSV, 1x equals the held-out accuracy, no rise with noise."""

import csv

import torch

from eval.robustness import COLUMNS, main, wilson


def test_sweep_csv_and_figures(run_dir, capsys):
    tmp_path = run_dir
    held_out_accuracy = torch.load(tmp_path / "classifier.pt", weights_only=True)["calibration"][
        "held_out_accuracy"
    ]
    assert main(["--run", str(tmp_path), "--multipliers", "1,4", "--seeds", "2"]) == 0
    with open(tmp_path / "robustness.csv", newline="") as handle:
        reader = csv.DictReader(handle)
        assert reader.fieldnames == COLUMNS
        rows = list(reader)
    assert [(r["kind"], float(r["multiplier"])) for r in rows] == [
        ("sensor", 1.0), ("sensor", 4.0), ("actuation", 1.0), ("actuation", 4.0)
    ]  # fmt: skip
    for kind in ("sensor", "actuation"):
        one, four = (r for r in rows if r["kind"] == kind)
        assert int(one["responses"]) == 2 * 3 * 6
        assert float(four["accuracy"]) <= float(one["ci_high"])  # no rise beyond the interval
    # at 1x, the first draw is the classifier's own held-out set: run it alone to compare exactly
    assert (
        main(["--run", str(tmp_path), "--multipliers", "1", "--seeds", "1", "--out", str(tmp_path / "one")])
        == 0
    )
    with open(tmp_path / "one" / "robustness.csv", newline="") as handle:
        first = next(csv.DictReader(handle))
    assert float(first["accuracy"]) == held_out_accuracy
    for name in ("robustness_sensor.png", "robustness_actuation.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert "accuracy" in capsys.readouterr().out


def test_wilson_interval():
    low, high = wilson(90, 100)
    assert 0.82 < low < 0.9 < high < 0.95
    assert wilson(10, 10)[1] == 1.0


def test_mcnemar_counts_the_responses_only_one_gets_right():
    import numpy as np
    from scipy.stats import binomtest

    from eval.robustness import mcnemar

    first = np.array([True] * 10 + [False] * 2 + [True] * 5)
    second = np.array([False] * 10 + [True] * 2 + [True] * 5)
    assert mcnemar(first, second) == (10, 2, binomtest(10, 12).pvalue)
    assert mcnemar(first, first) == (0, 0, 1.0)
