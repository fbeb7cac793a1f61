"""The sequence x classifier table: its rows and its refusals."""

import json

import numpy as np
import pytest

from eval.classifiers import COLUMNS, chance_ece, main, reliability
from eval.excite import main as excite
from vecsim.identification.methods import fit_temperature, softmax


def test_a_folder_gives_a_row_per_method_and_noise(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "prbs-4"
    assert (
        excite(["prbs", "--slots", "4", "--budget-s", "20", "--realisations", "6", "--out", str(folder)]) == 0
    )
    capsys.readouterr()
    assert main(["--runs", str(folder), "--series", "2", "--noise", "1,2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["method"], r["noise"]) for r in rows] == [
        (m, k)
        for m in ("softdtw", "lsq", "likelihood", "marginal", "softdtw-hw", "lsq-hw", "limit", "limit-mc")
        for k in (1.0, 2.0)
    ]
    for row in rows:
        assert list(row) == COLUMNS and row["responses"] == 2 * 3 and row["slots"] == 4
        assert row["ci_low"] <= row["accuracy"] <= row["ci_high"] and 0 <= row["unknown"] <= 1
        assert 0 < row["thruster_on_time_s"] <= 20 * 1.1
    assert next(r for r in rows if r["method"] == "lsq" and r["noise"] == 1.0)["accuracy"] == 1.0
    assert {r["vary"] for r in rows} == {"both"}
    # one noise at a time: at 1x every choice simulates the same responses; at 4x only the one named
    import eval.classifiers as classifiers

    asked = []
    original = classifiers.scale_noise

    def recording(manifest, sensor, actuation):
        asked.append((sensor, actuation))
        return original(manifest, sensor=sensor, actuation=actuation)

    monkeypatch.setattr(classifiers, "scale_noise", recording)
    for vary in ("sensor", "actuation"):
        assert main(["--runs", str(folder), "--series", "1", "--noise", "1,4", "--vary", vary,
                     "--methods", "lsq", "--json"]) == 0  # fmt: skip
        capsys.readouterr()
    monkeypatch.undo()
    assert asked == [(1.0, 1.0), (4.0, 1.0), (1.0, 1.0), (1.0, 4.0)]
    for vary in ("sensor", "actuation"):
        assert main(["--runs", str(folder), "--series", "2", "--noise", "1,4", "--vary", vary,
                     "--methods", "lsq", "--json"]) == 0  # fmt: skip
        alone = json.loads(capsys.readouterr().out)
        assert [(r["vary"], r["noise"]) for r in alone] == [(vary, 1.0), (vary, 4.0)]
        same = next(r for r in rows if r["method"] == "lsq" and r["noise"] == 1.0)
        assert {k: v for k, v in alone[0].items() if k != "vary"} == {
            k: v for k, v in same.items() if k != "vary"
        }
    assert main(["--runs", str(folder), "--series", "2", "--noise", "1", "--paired", "--json"]) == 0
    paired = json.loads(capsys.readouterr().out)  # the same responses as the first table's at 1x
    for row, plain in zip(paired, (r for r in rows if r["noise"] == 1.0)):
        assert {k: row[k] for k in COLUMNS} == plain and row["against"] == "softdtw"
        assert 0.0 <= row["p_mcnemar"] <= 1.0 and row["only_this"] + row["only_against"] <= row["responses"]
    assert paired[0]["only_this"] == paired[0]["only_against"] == 0 and paired[0]["p_mcnemar"] == 1.0
    assert main(["--runs", str(folder), "--methods", "dtw"]) == 2
    assert (
        "--methods: ['dtw'] not among softdtw, lsq, likelihood, marginal, softdtw-hw, lsq-hw, limit"
        in capsys.readouterr().err
    )
    assert main(["--runs", str(folder), "--noise", "2"]) == 2
    assert "--noise must include 1" in capsys.readouterr().err


def test_uncertainty_levels_share_their_spacecraft_and_draw_a_figure(tmp_path, capsys):
    """Each --uncertainty level is a row per method and noise; right + wrong + unknown is every
    response; the figure is written, and not replaced without --overwrite."""
    folder = tmp_path / "pitch"
    assert (
        excite(["pitch", "--slots", "1", "--budget-s", "5", "--realisations", "6", "--out", str(folder)]) == 0
    )
    capsys.readouterr()
    figure = tmp_path / "accuracy.png"
    argv = ["--runs", str(folder), "--series", "4", "--noise", "1", "--methods", "likelihood,lsq"]
    assert main([*argv, "--uncertainty", "0,4", "--plot", str(figure), "--paired", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["method"], r["uncertainty"]) for r in rows] == [
        (m, u) for m in ("likelihood", "lsq") for u in (0.0, 4.0)
    ]
    for row in rows:
        assert list(row)[: len(COLUMNS)] == COLUMNS and row["responses"] == 4 * 3
        assert abs(row["right"] + row["wrong"] + row["unknown"] - 1.0) < 1e-12
        assert 0.0 <= row["ece"] <= 1.0 and sum(b[0] for b in row["reliability"]) == row["responses"]
        assert row["right"] <= row["accuracy"]
    assert figure.stat().st_size > 10_000
    assert main([*argv, "--uncertainty", "0,4", "--plot", str(figure)]) == 2
    assert f"--plot {figure} exists: give --overwrite to replace it" in capsys.readouterr().err
    saved = tmp_path / "rows.json"  # the table and the figure again from the saved rows
    saved.write_text(json.dumps(rows))
    assert main(["--rows", str(saved), "--plot", str(tmp_path / "again.png")]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| sequence | method | both noise | uncertainty |") and len(table) == 2 + len(
        rows
    )
    assert "only it / only likelihood (McNemar p)" in table[0]
    assert (tmp_path / "again.png").stat().st_size > 10_000


def test_told_the_noise_the_likelihood_keeps_its_open_set(tmp_path, capsys):
    """At 2x noise the likelihood that assumes the manifest's noise calls every response "unknown";
    told each row's noise (--assume-noise) it calls none of them so."""
    folder = tmp_path / "pitch"
    assert (
        excite(["pitch", "--slots", "1", "--budget-s", "5", "--realisations", "6", "--out", str(folder)]) == 0
    )
    capsys.readouterr()
    argv = ["--runs", str(folder), "--series", "3", "--noise", "1,2", "--methods", "likelihood", "--json"]
    unknown = {}
    for told in (False, True):
        assert main(argv + ["--assume-noise"] * told) == 0
        unknown[told] = [r["unknown"] for r in json.loads(capsys.readouterr().out)]
    assert unknown == {False: [0.0, 1.0], True: [0.0, 0.0]}


def test_the_calibration_error_of_a_hand_made_table():
    """Two bins: 0.95 confident and right 3 times of 4 (|0.75 - 0.95| = 0.2), 0.55 confident and
    right 1 time of 2 (|0.5 - 0.55| = 0.05): ECE = 4/6 0.2 + 2/6 0.05."""
    confidence = np.array([0.95, 0.95, 0.95, 0.95, 0.55, 0.55])
    correct = np.array([True, True, True, False, True, False])
    table = reliability(confidence, correct)
    assert table["ece"] == pytest.approx(4 / 6 * 0.2 + 2 / 6 * 0.05)
    assert table["reliability"][9] == [4, pytest.approx(0.95), 0.75] and table["reliability"][5][0] == 2
    assert sum(n for n, _, _ in table["reliability"]) == 6


def test_the_calibration_error_of_chance_alone():
    """A calibrated method's ECE from sampling alone: one response at 0.5 is off by 0.5 whichever
    way it falls, certain answers by nothing, and the expectation over 4 at 0.75 is
    E|k/4 - 0.75| = 40.5/256 (binomial); simulated calibrated answers average it."""
    assert chance_ece([[1, 0.5, 1.0]] + [[0, None, None]] * 9) == pytest.approx(0.5)
    assert chance_ece([[5, 1.0, 1.0]]) == pytest.approx(0.0)
    assert chance_ece([[4, 0.75, 0.5]]) == pytest.approx(0.158203125)
    rng = np.random.default_rng(1)
    confidence = np.full(4, 0.75)
    drawn = [reliability(confidence, rng.random(4) < 0.75)["ece"] for _ in range(20000)]
    assert np.mean(drawn) == pytest.approx(0.158203125, abs=0.005)


def test_temperature_scaling_recovers_the_temperature_that_drew_the_labels():
    rng = np.random.default_rng(0)
    distances = rng.normal(size=(4000, 3))
    probabilities = softmax(-distances / 0.4)
    truth = np.array([rng.choice(3, p=p) for p in probabilities])
    assert fit_temperature(distances, truth) == pytest.approx(0.4, rel=0.08)
