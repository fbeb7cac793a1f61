"""Identification from telemetry: right configuration, open set, CSV round trip, bad telemetry."""

import json
import tomllib

import numpy as np
import pytest
import torch

from eval.identify import main
from tests.helpers import SEQUENCE
from vecsim.episodes.calibration import calibrate_classifier
from vecsim.inputs.manifest import load_manifest, parse_manifest, resolve_config_path
from vecsim.inputs.scenario import load_scenario
from vecsim.inputs.sequence import load_sequence
from vecsim.physics.simulate import simulate


@pytest.fixture(scope="module")
def classifiers(tmp_path_factory):
    out = {}
    for name in ("deployer", "deployer6"):
        manifest = load_manifest(name)
        sequence = load_sequence(SEQUENCE, manifest)
        path = tmp_path_factory.mktemp(name) / "classifier.pt"
        calibrate_classifier(manifest, load_scenario("speed"), sequence, realisations=20).save(path)
        out[name] = (manifest, sequence, path)
    return out


def write_npz(path, manifest, stage, sequence, seed):
    np.savez(path, **simulate(manifest, stage, sequence, realisations=1, seed=seed))
    return path


@pytest.mark.parametrize("name", ["deployer", "deployer6"])
def test_every_configuration_is_identified(classifiers, tmp_path, capsys, name):
    manifest, sequence, path = classifiers[name]
    for stage, config in enumerate(manifest.configurations):
        telemetry = write_npz(tmp_path / f"s{stage}.npz", manifest, stage, sequence, seed=100 + stage)
        assert main(["classify", "--classifier", str(path), "--telemetry", str(telemetry)]) == 0
        text = capsys.readouterr().out
        assert f"configuration: {config.name} (margin" in text, text


def test_off_manifest_payload_is_unknown(classifiers, tmp_path, capsys):
    """P2 weighs 400 kg instead of 200 kg: no configuration of the manifest matches."""
    manifest, sequence, path = classifiers["deployer"]
    data = tomllib.loads(resolve_config_path("deployer").read_text())
    data["payloads"]["P2"]["mass"] = 400.0
    heavy = parse_manifest(data, source="heavy.toml")
    telemetry = write_npz(tmp_path / "heavy.npz", heavy, 0, sequence, seed=5)
    assert main(["classify", "--classifier", str(path), "--telemetry", str(telemetry), "--json"]) == 0
    said = capsys.readouterr()
    assert "note: " in said.err and "simulated with the manifest deployer (content " in said.err
    result = json.loads(said.out)
    assert result["configuration"] == "unknown" and not result["known"]
    assert min(result["distances"].values()) > result["threshold"]


def test_csv_round_trip_and_fit_from_telemetry(classifiers, tmp_path, capsys):
    manifest, sequence, path = classifiers["deployer"]
    npz = write_npz(tmp_path / "s1.npz", manifest, 1, sequence, seed=7)
    data = np.load(npz)
    csv = tmp_path / "s1.csv"
    rows = np.column_stack([data["t"], data["omega_measured"][0]])
    np.savetxt(csv, rows, delimiter=",", header="t,wx,wy,wz", comments="", fmt="%.17g")
    assert main(["classify", "--classifier", str(path), "--telemetry", str(npz), "--json"]) == 0
    from_npz = capsys.readouterr().out
    assert main(["classify", "--classifier", str(path), "--telemetry", str(csv), "--json"]) == 0
    assert capsys.readouterr().out == from_npz
    # a classifier fitted from labelled recordings alone identifies a new recording
    files, labels = [], []
    for stage, config in enumerate(manifest.configurations):
        for k in range(4):
            files.append(
                str(
                    write_npz(
                        tmp_path / f"f{stage}{k}.npz", manifest, stage, sequence, seed=200 + 10 * stage + k
                    )
                )
            )
            labels.append(config.name.replace(" ", "_"))
    out = tmp_path / "fitted.pt"
    assert (
        main(["fit", "--telemetry", *files, "--labels", *labels, "--duration", "20", "--out", str(out)]) == 0
    )
    capsys.readouterr()
    assert main(["classify", "--classifier", str(out), "--telemetry", str(csv)]) == 0
    assert "configuration: P1_deployed,_P2_aboard" in capsys.readouterr().out
    # fitted without the last configuration, a recording of it is unknown, by the fitted threshold
    partial = tmp_path / "partial.pt"
    args = [
        "fit",
        "--telemetry",
        *files[:-4],
        "--labels",
        *labels[:-4],
        "--duration",
        "20",
        "--out",
        str(partial),
    ]
    assert main(args) == 0
    capsys.readouterr()
    assert main(["classify", "--classifier", str(partial), "--telemetry", files[-1]]) == 0
    printed = capsys.readouterr().out
    assert "configuration: unknown" in printed and "calibrated on the responses it was fitted to" in printed


@pytest.mark.parametrize(
    "content, message",
    [
        ("t,wx,wy\n0,0,0\n", "missing column(s) ['wz']"),
        ("t,wx,wy,wz\n0,0,0,0\n0.1,nan,0,0\n", "line 3: wx is 'nan', not a decimal number"),
        ("t,wx,wy,wz\n0,0,0,0\n0.1,1_000,0,0\n", "line 3: wx is '1_000', not a decimal number"),
        ("t,wx,wy,wz\n0,0,0,0\n0,1,0,0,0\n", "line 3 has 5 fields, the header 4"),
        ("t,wx,wx,wy,wz\n0,0,0,0,0\n", "the header names the column 'wx' twice"),
        ("t,wx,wy,wz\n0,1e308,0,0\n0.1,0,0,0\n", "is beyond 10 rad/s"),
        ("t,wx,wy,wz\n0,0,0,0\n0.2,0,0,0\n0.1,0,0,0\n", "time is not increasing at sample 2"),
        ("t,wx,wy,wz\n0,0,0,0\n0.1,0,0,0\n0.2,0,0,0\n", "but the sequence runs from 0 to 20 s"),
        ("t,wx,wy,wz\n" + "".join(f"{0.3 * k},0,0,0\n" for k in range(100)), "cannot resample"),
        ("t,wx,wy,wz\n0,0,0,0\n0.1,zero,0,0\n", "line 3: wx is 'zero', not a decimal number"),
    ],
)
def test_bad_telemetry_is_refused(classifiers, tmp_path, capsys, content, message):
    _, _, path = classifiers["deployer"]
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    assert main(["classify", "--classifier", str(path), "--telemetry", str(bad)]) == 2
    assert message in capsys.readouterr().err


def test_fit_refuses_mismatched_labels_and_writes_nothing(classifiers, tmp_path, capsys):
    manifest, sequence, _ = classifiers["deployer"]
    telemetry = write_npz(tmp_path / "a.npz", manifest, 0, sequence, seed=1)
    out = tmp_path / "fitted.pt"
    args = ["fit", "--telemetry", str(telemetry), "--labels", "a", "b", "--duration", "20", "--out", str(out)]
    assert main(args) == 2
    assert "1 telemetry files but 2 labels" in capsys.readouterr().err
    assert not out.exists()
    other = write_npz(tmp_path / "b.npz", manifest, 1, sequence, seed=2)
    args = ["fit", "--telemetry", str(telemetry), str(other), "--labels", "a", "b", "--duration", "40",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    assert "but the sequence runs from 0 to 40 s" in capsys.readouterr().err
    assert not out.exists()
    # one response of a configuration gives no spread for the open-set threshold
    again = write_npz(tmp_path / "a2.npz", manifest, 0, sequence, seed=3)
    args = ["fit", "--telemetry", str(telemetry), str(again), str(other), "--labels", "a", "a", "b",
            "--duration", "20", "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    assert "--labels: responses per configuration {'b': 1}; the open-set threshold needs at least 2" in (
        capsys.readouterr().err
    )
    assert not out.exists()


def test_lsq_method_identifies_and_estimates_the_inertia(classifiers, tmp_path, capsys):
    """--method lsq on the same telemetry: the right configuration and the inertia with its 1-sigma;
    a CSV without wheel speeds is refused by name."""
    manifest, sequence, path = classifiers["deployer"]
    for stage, config in enumerate(manifest.configurations):
        telemetry = write_npz(tmp_path / f"s{stage}.npz", manifest, stage, sequence, seed=200 + stage)
        args = ["classify", "--classifier", str(path), "--telemetry", str(telemetry), "--method", "lsq"]
        assert main([*args, "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["configuration"] == config.name
        truth = config.massprops.inertia
        sigma = result["inertia_sigma"]
        assert abs(result["inertia"][1][1] - truth[1, 1]) < 4 * sigma["Iyy"]
        assert main(args) == 0
        assert "inertia estimate (kg m^2, 1-sigma): Ixx" in capsys.readouterr().out
    data = np.load(tmp_path / "s0.npz")
    rows = np.column_stack([data["t"], data["omega_measured"][0]])
    (tmp_path / "t.csv").write_text("t,wx,wy,wz\n" + "\n".join(",".join(map(str, r)) for r in rows))
    assert main(["classify", "--classifier", str(path), "--telemetry", str(tmp_path / "t.csv"),
                 "--method", "lsq"]) == 2  # fmt: skip
    assert "missing column(s) ['wheel1'" in capsys.readouterr().err
    flat = np.column_stack([data["t"], np.zeros((len(data["t"]), 3 + manifest.n_wheels))])
    names = ",".join(f"wheel{m + 1}" for m in range(manifest.n_wheels))
    (tmp_path / "flat.csv").write_text(
        f"t,wx,wy,wz,{names}\n" + "\n".join(",".join(map(str, r)) for r in flat)
    )
    assert main(["classify", "--classifier", str(path), "--telemetry", str(tmp_path / "flat.csv"),
                 "--method", "lsq"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    wheels = ",".join(f"wheel{m + 1}" for m in range(manifest.n_wheels))
    rows = np.column_stack([rows, data["wheel_speed"][0]])
    (tmp_path / "w.csv").write_text(f"t,wx,wy,wz,{wheels}\n" + "\n".join(",".join(map(str, r)) for r in rows))
    assert main(["classify", "--classifier", str(path), "--telemetry", str(tmp_path / "w.csv"),
                 "--method", "lsq", "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["configuration"] == manifest.configurations[0].name


def test_likelihood_method_identifies_and_flags_a_much_heavier_payload(classifiers, tmp_path, capsys):
    """--method likelihood: every configuration on noisy telemetry; P2 at 800 kg instead of 200 kg is
    unknown (at 400 kg it is flagged in only some series: docs/RESULTS.md)."""
    manifest, sequence, path = classifiers["deployer"]
    for stage, config in enumerate(manifest.configurations):
        telemetry = write_npz(tmp_path / f"s{stage}.npz", manifest, stage, sequence, seed=300 + stage)
        assert main(["classify", "--classifier", str(path), "--telemetry", str(telemetry),
                     "--method", "likelihood", "--json"]) == 0  # fmt: skip
        assert json.loads(capsys.readouterr().out)["configuration"] == config.name
    data = tomllib.loads(resolve_config_path("deployer").read_text())
    data["payloads"]["P2"]["mass"] = 800.0
    telemetry = write_npz(
        tmp_path / "heavy.npz", parse_manifest(data, source="heavy.toml"), 0, sequence, seed=5
    )
    assert (
        main(["classify", "--classifier", str(path), "--telemetry", str(telemetry), "--method", "likelihood"])
        == 0
    )
    text = capsys.readouterr().out
    assert "configuration: unknown" in text and "the chi-square quantile at 1 - 0.001" in text


def test_float32_and_jittered_timestamps_give_the_same_series():
    """The soft-DTW path reads float32 or jittered times (within a thousandth of a step) as the
    regular samples they are; 1% jitter is refused, naming the steps."""
    from vecsim.identification.preprocessing import TelemetryError, telemetry_series

    t = np.arange(201) * 0.1
    rates = np.random.default_rng(0).normal(0.0, 1e-3, (2, 201, 3))
    exact = telemetry_series(t, rates, 20.0, 2.0, 1000.0)
    jitter = np.random.default_rng(1).uniform(-4e-5, 4e-5, t.shape)
    for times in (t.astype(np.float32), t + jitter):
        assert torch.equal(telemetry_series(times, rates, 20.0, 2.0, 1000.0), exact)
    with pytest.raises(TelemetryError, match="not evenly spaced, within 0.001 of a step"):
        telemetry_series(t + 25 * jitter, rates, 20.0, 2.0, 1000.0)
    long = np.arange(2000) * 0.10009  # even steps, 0.09% long: sample 1999 is 1.8 steps late
    with pytest.raises(TelemetryError, match="whole multiple of it, within 0.001 of a step over the whole"):
        telemetry_series(long, np.zeros((1, 2000, 3)), 200.0, 2.0, 1000.0)
    with pytest.raises(TelemetryError, match="needs a sample at t = 0"):
        telemetry_series(t[:-1] + 0.05, rates[:, 1:], 10.0, 2.0, 1000.0)


def test_every_method_answers_through_one_interface(classifiers):
    """vecsim.identification.methods: each method, built for the manifest's configurations, names
    the simulated configuration with the same keys; least squares without wheel speeds is refused."""
    from vecsim.identification.classifier import BarycenterClassifier
    from vecsim.identification.methods import METHODS, build_method
    from vecsim.identification.preprocessing import TelemetryError

    manifest, sequence, path = classifiers["deployer"]
    classifier = BarycenterClassifier.load(path)
    stage = 1
    out = simulate(manifest, stage, sequence, realisations=2, seed=300)
    for name in METHODS:
        method = build_method(name, classifier, manifest, sequence, manifest.configurations)
        results = method.identify(out["t"], out["omega_measured"], out["wheel_speed"])
        assert [r["nearest"] for r in results] == [manifest.configurations[stage].name] * 2, name
        assert {"configuration", "nearest", "distances", "threshold", "known"} <= set(results[0]), name
        assert set(results[0]["distances"]) == {c.name for c in manifest.configurations}, name
    with pytest.raises(TelemetryError, match="least squares needs the wheel speeds"):
        build_method("lsq", classifier, manifest, sequence, manifest.configurations).identify(
            out["t"], out["omega_measured"]
        )
    with pytest.raises(ValueError, match="unknown identification method 'dtw'"):
        build_method("dtw", classifier, manifest, sequence, manifest.configurations)
