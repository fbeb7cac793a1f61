"""Every command refuses bad input by name: exit status 2, a message that names the problem, no
traceback, and nothing the user had is changed.

``CASES`` is the table: (command, arguments, part of the message). A new flag gets its row here.
Arguments may name the files of the ``bad`` fixture as ``{name}`` (``{run}`` is a small trained
run folder, whose checksum is compared before and after every case).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.design import main as design
from agents.train import main as train
from eval.baselines import main as baselines
from eval.bench.cli import main as bench
from eval.bench.compare_softdtw import main as compare
from eval.classifiers import main as classifiers
from eval.detection import main as detection
from eval.excite import main as excite
from eval.identify import main as identify
from eval.plots import main as plots
from eval.robustness import main as robustness
from tests import helpers
from tests.helpers import checksum, make_run_dir, run_command, training_flags
from vecsim.inputs.manifest import resolve_config_path
from vecsim.physics.simulate import main as simulate

ROOT = Path(__file__).parents[1]
SEQUENCE = str(helpers.SEQUENCE)
SIM = ["--manifest", "deployer", "--stage", "0", "--sequence", SEQUENCE]
TRAIN = training_flags()
CLASSIFY = ["classify", "--run", "{run}", "--telemetry"]
FIT = [
    "fit",
    "--telemetry",
    "{tel1}",
    "{tel2}",
    "{tel3}",
    "{tel4}",
    "--labels",
    "a",
    "a",
    "b",
    "b",
    "--out",
    "{tmp}/c.pt",
]


def _manifest_with(tmp: Path, name: str, old: str, new: str) -> str:
    text = resolve_config_path("deployer").read_text()
    assert old in text
    path = tmp / f"{name}.toml"
    path.write_text(text.replace(old, new))
    return str(path)


@pytest.fixture(scope="module")
def bad(tmp_path_factory, run_dir_module):
    """Bad files of every kind, and the run folder the commands read."""
    tmp = tmp_path_factory.mktemp("bad")
    files = {"tmp": str(tmp), "run": str(run_dir_module)}
    (tmp / "adir").mkdir()
    files["adir"] = str(tmp / "adir")
    (tmp / "afile").write_text("x")
    files["afile"] = str(tmp / "afile")
    (tmp / "binary.toml").write_bytes(b"\x00\xff\xfe\x89PNG\r\n")
    files["binary"] = str(tmp / "binary.toml")
    (tmp / "latin1.json").write_bytes('[{"duration": 5.0}] # caf\xe9'.encode("latin-1"))
    files["latin1"] = str(tmp / "latin1.json")
    (tmp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    files["deep"] = str(tmp / "deep.json")
    (tmp / "bigint.json").write_text('[{"duration": 1' + "0" * 5000 + "}]")
    files["bigint"] = str(tmp / "bigint.json")
    (tmp / "forever.json").write_text('[{"duration": 1e9}]')
    files["forever"] = str(tmp / "forever.json")
    (tmp / "latin1.csv").write_bytes("t,wx,wy,wz\n0,0,0,0 # \xe9\n".encode("latin-1"))
    files["latin1_csv"] = str(tmp / "latin1.csv")
    (tmp / "corrupt.npz").write_bytes(b"PK\x03\x04 this is not a zip archive")
    files["corrupt_npz"] = str(tmp / "corrupt.npz")
    np.savez(
        tmp / "object.npz", t=np.array([0.0, 0.1]), omega_measured=np.array([{"a": 1}, None], dtype=object)
    )
    files["object_npz"] = str(tmp / "object.npz")
    np.savez(tmp / "strings.npz", t=np.array(["0", "0.1"]), omega_measured=np.zeros((2, 3)))
    files["string_npz"] = str(tmp / "strings.npz")
    np.savez(tmp / "four.npz", t=np.arange(5) * 0.1, omega_measured=np.zeros((1, 1, 5, 3)))
    files["four_npz"] = str(tmp / "four.npz")
    (tmp / "text.npz").write_text("t,wx,wy,wz\n0,0,0,0\n")
    files["text_npz"] = str(tmp / "text.npz")
    np.savez(tmp / "two.npz", t=np.arange(5) * 0.1, omega_measured=np.zeros((1, 5, 2)))
    files["two_npz"] = str(tmp / "two.npz")
    t = np.arange(201) * 0.1  # 20 s at 10 Hz, the four-slot sequence of the run
    rows = "".join(f"{v:.1f},0,0,0\n" for v in t)
    (tmp / "telemetry.csv").write_text("t,wx,wy,wz\n" + rows)
    files["telemetry"] = str(tmp / "telemetry.csv")
    for k in range(1, 5):  # four distinct responses: a rate about x rising at k micro-rad/s each second
        (tmp / f"tel{k}.csv").write_text("t,wx,wy,wz\n" + "".join(f"{v:.1f},{k * v:.3f}e-6,0,0\n" for v in t))
        files[f"tel{k}"] = str(tmp / f"tel{k}.csv")
    (tmp / "copy_of_tel1.csv").write_bytes((tmp / "tel1.csv").read_bytes())
    files["copy_of_tel1"] = str(tmp / "copy_of_tel1.csv")
    files["huge_slot"] = _manifest_with(tmp, "huge_slot", "slot_duration = 5.0", "slot_duration = 1e308")
    files["wild_rate"] = _manifest_with(tmp, "wild_rate", "omega0_sigma = 1.0e-4", "omega0_sigma = 1.0")
    for name, line in (("negative_tilt", "thruster_tilt_sigma = -0.001"), ("loose_bus", "bus_inertia_sigma = 0.5"),
                       ("unknown_error", "bus_mass_sigma = 0.01")):  # fmt: skip
        files[name] = _manifest_with(
            tmp, name, "omega0_sigma = 1.0e-4", f"omega0_sigma = 1.0e-4\n[uncertainty]\n{line}"
        )
    files["huge_int"] = _manifest_with(tmp, "huge_int", "max_slots = 10", "max_slots = 1" + "0" * 5000)
    files["same_name"] = _manifest_with(
        tmp, "same_name", 'order = ["P1", "P2"]',
        'configurations = [{name = "A", aboard = ["P1"]}, {name = "A", aboard = ["P2"]}]',
    )  # fmt: skip
    files["same_aboard"] = _manifest_with(
        tmp, "same_aboard", 'order = ["P1", "P2"]',
        'configurations = [{name = "A", aboard = ["P1"]}, {name = "B", aboard = ["P1"]}]',
    )  # fmt: skip
    big = "1" + "0" * 400  # an integer beyond the range of a float
    files["bigint_mass"] = _manifest_with(tmp, "bigint_mass", "mass = 10000.0", f"mass = {big}")
    files["twice_aboard"] = _manifest_with(
        tmp, "twice_aboard", 'order = ["P1", "P2"]',
        'configurations = [{name = "A", aboard = ["P1", "P2"]}, {name = "B", aboard = ["P2", "P2"]}]',
    )  # fmt: skip
    files["slow_gyro"] = _manifest_with(tmp, "slow_gyro", "rate_hz = 10.0", "rate_hz = 0.1")
    files["huge_radius"] = _manifest_with(tmp, "huge_radius", "radius = 1.83", "radius = 1e300")
    files["no_pulse"] = _manifest_with(tmp, "no_pulse", "min_on_time = 0.02 ", "min_on_time = 0.5 ")
    speed = (ROOT / "configs" / "scenarios" / "speed.toml").read_text()
    for name, old, new in (("gamma_bigint", "gamma = 0.1 ", f"gamma = {big} "), ("n_init_huge", "n_init = 1", "n_init = 1000000000000"),
                           ("mib0", "max_iter_barycenter = 100", "max_iter_barycenter = 0"), ("a0_huge", "a0 = 1.0 ", "a0 = 1e308 "),
                           ("hz03", "sample_hz = 1.0 ", "sample_hz = 0.3 "),
                           ("std_true", "total_frames = 20000", "total_frames = 20000\nlog_std_max = true"),
                           ("std_low", "total_frames = 20000", "total_frames = 20000\nlog_std_max = -1.0")):  # fmt: skip
        assert old in speed, old
        (tmp / f"{name}.toml").write_text(speed.replace(old, new))
        files[name] = str(tmp / f"{name}.toml")
    for name, old, new in (("gamma_subnormal", "gamma = 0.1 ", "gamma = 5e-324 "),
                           ("realis1", "realisations = 10 ", "realisations = 1 "),
                           ("rate_scale_tiny", "rate_scale = 1000.0", "rate_scale = 1e-300"),
                           ("a1_negative", "a1 = 0.1 ", "a1 = -0.1 "), ("a3_zero", "a3 = 0.5 ", "a3 = 0.0 "),
                           ("a2_subnormal", "a2 = 0.1 ", "a2 = 5e-324 ")):  # fmt: skip
        assert old in speed, old
        (tmp / f"{name}.toml").write_text(speed.replace(old, new))
        files[name] = str(tmp / f"{name}.toml")
    (tmp / "nan.json").write_text('[{"duration": NaN}]')
    files["nan_json"] = str(tmp / "nan.json")
    (tmp / "twice.json").write_text('[{"duration": 5.0, "duration": 50.0}]')
    files["twice_json"] = str(tmp / "twice.json")
    rows = "".join(f"{v:.1f},1e308,0,0\n" for v in t)
    (tmp / "huge_rates.csv").write_text("t,wx,wy,wz\n" + rows)
    files["huge_rates"] = str(tmp / "huge_rates.csv")
    rows = "".join(f"{v:.1f},{0.05 * v:.4f},0,0\n" for v in t)  # 1 rad/s at 20 s: deg/s written as rad/s
    (tmp / "deg_rates.csv").write_text("t,wx,wy,wz\n" + rows)
    files["deg_rates"] = str(tmp / "deg_rates.csv")
    torch.save({"format": 5, "actor": {}, "critic": {}, "optimizer": {}}, tmp / "checkpoint.pt")
    files["checkpoint"] = str(tmp / "checkpoint.pt")
    (tmp / "bigint_thruster.json").write_text('[{"thrusters": [' + big + ", 0, 0, 0, 0, 0]}]")
    files["bigint_thruster"] = str(tmp / "bigint_thruster.json")
    np.savez(tmp / "R0.npz", t=np.arange(201) * 0.1, omega_measured=np.zeros((0, 201, 3)))
    files["R0"] = str(tmp / "R0.npz")
    (tmp / "bigfield.csv").write_text("t,wx,wy,wz\n" + "0" * 200_000 + ",0,0,0\n")
    files["bigfield"] = str(tmp / "bigfield.csv")
    np.savez(tmp / "complex.npz", t=np.arange(201) * (0.1 + 0j), omega_measured=np.zeros((1, 201, 3)))
    files["complex"] = str(tmp / "complex.npz")
    good = torch.load(run_dir_module / "classifier.pt", weights_only=True)
    for name, change in {
        "no_keys": lambda c: c.pop("barycenters"),
        "gamma0": lambda c: c.update(gamma=0.0),
        "hz0": lambda c: c.update(sample_hz=0.0),
        "few_names": lambda c: c.update(configurations=c["configurations"][:1]),
        "no_centers": lambda c: c.update(configurations=[], barycenters=c["barycenters"][:0]),
        "same_names": lambda c: c.update(configurations=["a", "a", "b"]),
        "format_true": lambda c: c.update(format=True),
        "gamma_huge": lambda c: c.update(gamma=1e300),
        "seed_bad": lambda c: c["calibration"].update(seed="x"),
        "realisations_bad": lambda c: c["calibration"].update(realisations=-3),
    }.items():
        broken = {k: dict(v) if isinstance(v, dict) else v for k, v in good.items()}
        change(broken)
        torch.save(broken, tmp / f"{name}.pt")
        files[name] = str(tmp / f"{name}.pt")
    return files


@pytest.fixture(scope="module")
def run_dir_module(tmp_path_factory):
    """The ``run_dir`` fixture of conftest, built once for this module."""
    return make_run_dir(tmp_path_factory.mktemp("run"))


CASES = [
    # vecsim.physics.simulate
    (simulate, ["--manifest", "{adir}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "is a directory, not a manifest file"),
    (simulate, ["--manifest", "{binary}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "not a text file in UTF-8"),
    (simulate, ["--manifest", "{huge_slot}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "simulation.slot_duration must be finite and at most 1e+09 in magnitude"),
    (simulate, ["--manifest", "{wild_rate}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "noise.omega0_sigma 1.0 rad/s is above simulation.rate_limit"),
    (simulate, ["--manifest", "{huge_int}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "not valid TOML"),
    (simulate, ["--manifest", "{same_name}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "configurations 0 and 1 have the same name 'A'"),
    (simulate, ["--manifest", "{same_aboard}", "--stage", "0", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "have the same payloads aboard ['P1']"),
    (simulate, ["--manifest", "{bigint_mass}", *SIM[2:], "--out", "{tmp}/x.npz"], "bus.mass must be finite and at most"),
    (simulate, ["--manifest", "{twice_aboard}", *SIM[2:], "--out", "{tmp}/x.npz"], "names payload(s) ['P2'] twice"),
    (simulate, ["--manifest", "{slow_gyro}", *SIM[2:], "--out", "{tmp}/x.npz"], "gyro.rate_hz 0.1 gives no whole number of samples"),
    (simulate, ["--manifest", "{huge_radius}", *SIM[2:], "--out", "{tmp}/x.npz"], "bus.radius must be finite and at most"),
    (simulate, ["--manifest", "{no_pulse}", *SIM[2:], "--out", "{tmp}/x.npz"], "no thruster could ever fire"),
    (simulate, [*SIM[:5], "{bigint_thruster}", "--out", "{tmp}/x.npz"], "field 'thrusters'[0]: not a finite number"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--seed", "99999999999999999999999"], "argument --seed: must be in 0..2147483647"),
    (simulate, [*SIM[:5], "{adir}", "--out", "{tmp}/x.npz"], "argument --sequence: {adir} is a directory"),
    (simulate, [*SIM[:5], "{latin1}", "--out", "{tmp}/x.npz"], "latin1.json: not a text file in UTF-8"),
    (simulate, [*SIM[:5], "{deep}", "--out", "{tmp}/x.npz"], "not valid JSON: nested too deep"),
    (simulate, [*SIM[:5], "{bigint}", "--out", "{tmp}/x.npz"], "not valid JSON"),
    (simulate, [*SIM[:5], "{forever}", "--out", "{tmp}/x.npz"], "more than an episode of the manifest"),
    (simulate, [*SIM, "--out", "{tmp}/x"], "argument --out: {tmp}/x must end in .npz"),
    (simulate, [*SIM, "--out", "{adir}"], "argument --out: {adir} must end in .npz"),
    (simulate, [*SIM, "--out", "{afile}/x.npz"], "{afile} is a file, not a folder"),
    (simulate, [*SIM, "--out", "/proc/no/x.npz"], "--out /proc/no: cannot create the folder"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--plot", "{tmp}/p.xyz"], "argument --plot: {tmp}/p.xyz must end in"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--omega0", "1e300,0,0"], "is not a deployer's rate"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--omega0", "1,2"], "--omega0 must be 3 finite numbers"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--realisations", "0"], "argument --realisations: must be an integer >= 1"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--realisations", "100000000"], "would need"),
    (simulate, [*SIM, "--out", "{tmp}/x.npz", "--device", "gpu0"], "argument --device: 'gpu0' is not a torch device"),
    (simulate, ["--manifest", "deployer", "--stage", "5", "--sequence", SEQUENCE, "--out", "{tmp}/x.npz"],
     "stage 5 does not exist"),
    (simulate, [*SIM[:5], "{tmp}/missing.json", "--out", "{tmp}/x.npz"], "missing.json: no such file"),
    # agents.train
    (train, [*TRAIN, "--out", "{run}"], "already holds"),
    (train, [*TRAIN, "--out", "{afile}"], "argument --out: {afile} is a file, not a folder"),
    (train, [*TRAIN, "--out", "{afile}/sub"], "{afile} is a file, not a folder"),
    (train, [*TRAIN, "--out", "/proc/no/run"], "cannot create the folder"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--device", "gpu0"], "'gpu0' is not a torch device"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--gamma", "1.5"], "--gamma must be in (0, 1], got 1.5"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--clip-range", "-1"], "--clip-range must be > 0 and <= 10, got -1.0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--ent-coef", "nan"], "--ent-coef must be finite"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--batch-size", "100"], "--batch-size 100 is larger than a rollout"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--eval-envs", "0"], "--eval-envs must be in 1..1,000,000, got 0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--eval-candidates", "-1"], "--eval-candidates must be in 0..1,000, got -1"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--eval-draws", "-2"], "--eval-draws must be in 0..1,000, got -2"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--collector-backend", "ray"], "argument --collector-backend: invalid choice"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--collector-backend", "distributed", "--master-port", "70000"],
     "argument --master-port: must be an integer in 1..65533"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--collector-backend", "distributed", "--connect-timeout", "0"],
     "argument --connect-timeout: must be a finite number > 0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--master-port", "29500"], "--master-port: only with --collector-backend"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--collector-backend", "distributed", "--rollout-timeout", "-1"],
     "argument --rollout-timeout: must be a finite number > 0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--rollout-timeout", "60"], "--rollout-timeout: only with --collector-backend"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--threads", "0"], "--threads must be in 1..1,024, got 0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--log-std-max", "wide"], "must be a number or none, got 'wide'"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--log-std-max", "0"], "--log-std-max must be > log_std_init (0), got 0.0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--threads", "5000"], "--threads must be in 1..1,024, got 5000"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--num-envs", "0"], "--num-envs must be in 1..1,000,000, got 0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "sprint"], "unknown scenario 'sprint'"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--num-envs", "100000"], "3,000,000 spacecraft; at most 1,000,000"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--manifest", "{binary}"], "not a text file in UTF-8"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--resume", "--overwrite"], "not allowed with argument"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{gamma_bigint}"], "classifier.gamma must be finite and at most"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{n_init_huge}"], "classifier.n_init must be in 1..100"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{mib0}"], "classifier.max_iter_barycenter must be in 1..10000"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{a0_huge}"], "reward.a0 must be finite and at most"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{std_true}"], "ppo.log_std_max must be a number or 'none', got True"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{std_low}"], "ppo.log_std_max must be > log_std_init (0), got -1.0"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--n-epochs", "100000000000"], "--n-epochs must be >= 1 and <= 1000"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--learning-rate", "1e300"], "--learning-rate must be finite and at most"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--seed", "-1"], "argument --seed: must be in 0..2147483647"),
    (train, [*TRAIN, "--out", "{tmp}/missing", "--resume"], "holds no checkpoint.pt to continue from"),
    (train, [*TRAIN, "--out", "{run}", "--overwrite", "--scenario", "{gamma_subnormal}"],
     "classifier.gamma must be finite and at most 1e+09 in magnitude, not subnormal, got 5e-324"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{rate_scale_tiny}"], "classifier.rate_scale must be in [0.001, 1e+09]"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{a1_negative}"], "reward.a1 must be 0 or in [1e-06, 1e+06], got -0.1"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{a2_subnormal}"], "reward.a2 must be finite and at most 1e+09 in magnitude, not subnormal"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{a3_zero}"], "reward.a3 must be > 0"),
    (train, [*TRAIN, "--out", "{tmp}/t2", "--resume"], "holds no checkpoint.pt to continue from"),
    # runs of another kind: an existing folder needs --overwrite
    (excite, ["pitch", "--slots", "1", "--budget-s", "5", "--out", "{run}"], "already holds"),
    (excite, ["pitch", "--slots", "1", "--budget-s", "5", "--out", "{tmp}/e1", "--realisations", "1"],
     "argument --realisations: must be at least 2, got '1'"),
    (excite, ["pitch", "--slots", "1", "--budget-s", "5", "--out", "{tmp}/e1", "--scenario", "{realis1}"],
     "classifier.realisations must be in 2..10000, got 1"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--scenario", "{realis1}"], "classifier.realisations must be in 2..10000, got 1"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--gamma", "5e-324"], "argument --gamma: must be 0 or at least 2.23e-308"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--num-envs", "1_6"], "argument --num-envs: must be an integer, got '1_6'"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--total-frames", "99999999999999999999"], "--total-frames must be in 1..10,000,000,000"),
    (train, [*TRAIN, "--out", "{tmp}/t", "--eval-draws", "100000"], "--eval-draws must be in 0..1,000"),
    (train, [*TRAIN, "--out", "{tmp}/ctl\x1b[31m"], "holds a control character; give a printable path"),
    (train, [*TRAIN, "--out", "{tmp}/new\nline"], "holds a control character; give a printable path"),
    (design, ["--max-slots", "1", "--out", "{tmp}/d1", "--realisations", "1"], "argument --realisations: must be at least 2"),
    (simulate, [*SIM, "--out", "{two_npz}"], "--out {two_npz} exists: give --overwrite to replace it"),
    (simulate, [*SIM, "--out", "{tmp}/s.npz", "--plot", "{afile}.png", "--stage", "x"], "argument --stage: must be an integer"),
    (robustness, ["--run", "{run}", "--multipliers", "1_0"], "argument --multipliers: must be comma-separated numbers"),
    (robustness, ["--run", "{run}", "--multipliers", "1,2,1"], "argument --multipliers: must not repeat a value"),
    (robustness, ["--run", "{run}", "--seeds", "99999999999"], "argument --seeds: must be at most 1000"),
    (classifiers, ["--runs", "{run}", "--methods", "softdtw,softdtw"], "--methods: 'softdtw,softdtw' names a method twice"),
    (classifiers, ["--runs", "{run}", "--noise", "1,1"], "argument --noise: must not repeat a value"),
    (classifiers, ["--runs", "{run}", "{run}/"], "is given twice (its rows would be counted twice)"),
    (baselines, ["--run", "{run}", "--run", "{run}/", "--paired"], "--run: {run} is given twice (it would be one row)"),
    (baselines, ["--paired"], "--paired compares with the first --run: give one"),
    (classifiers, ["--runs", "{run}", "--series", "100000000"], "argument --series: must be at most 10000"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "-1"], "argument --uncertainty: must be finite numbers >= 0"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "0,1,0"], "argument --uncertainty: must not repeat a value"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "100"],
     "--uncertainty 100 times uncertainty.bus_inertia_sigma 0.01 of deployer is 1, above 0.1"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "1", "--plot", "{tmp}/u.png"],
     "--plot draws accuracy against --uncertainty: give two values or more"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "0,1", "--plot", "{tmp}/u.txt"], "must end in .png or .pdf or .svg"),
    (classifiers, ["--runs", "{run}", "--uncertainty", "0,1", "--plot", "{afile}"], "must end in"),
    (classifiers, ["--rows", "{afile}"], "--rows {afile}: not the JSON of eval.classifiers --json"),
    (classifiers, ["--runs", "{run}", "--reliability", "{tmp}/r.txt"], "must end in .png or .pdf or .svg"),
    (classifiers, ["--runs", "{run}", "--reliability", "{two_npz}"], "must end in .png or .pdf or .svg"),
    (classifiers, ["--rows", "{deep}"], "--rows {deep}: not the JSON of eval.classifiers --json"),
    (classifiers, ["--rows", "{forever}"], "not the rows of eval.classifiers --json (each with sequence"),
    (classifiers, ["--rows", "{latin1}"], "--rows {latin1}: not the JSON of eval.classifiers --json"),
    (classifiers, ["--rows", "{afile}", "--runs", "{run}"], "argument --runs: not allowed with argument --rows"),
    (classifiers, [], "one of the arguments --runs --rows is required"),
    (detection, ["--run", "{run}", "--mass-errors", "-5"], "argument --mass-errors: must be finite numbers >= 0"),
    (detection, ["--run", "{run}", "--payload", "P9"], "--payload 'P9' is not a payload of deployer (P1, P2)"),
    (detection, ["--run", "{run}", "--uncertainty", "-1"], "argument --uncertainty: must be 0 or a finite number > 0"),
    (detection, ["--run", "{run}", "--methods", "limit"], "--methods: 'limit' must name some of softdtw, lsq"),
    (detection, ["--run", "{run}", "--noise", "0"], "argument --noise: must be"),
    (design, ["--uncertainty", "-1", "--out", "{tmp}/du"], "argument --uncertainty: must be 0 or a finite number > 0"),
    (design, ["--uncertainty", "1", "--out", "{tmp}/du"], "--uncertainty enters the objective through the likelihood"),
    (design, ["--uncertainty", "50", "--distance", "likelihood", "--out", "{tmp}/du"],
     "--uncertainty 50 times uncertainty.bus_inertia_sigma 0.01 of deployer is 0.5, above 0.1"),
    (simulate, ["--manifest", "{negative_tilt}", *SIM[2:], "--out", "{tmp}/x.npz"],
     "uncertainty.thruster_tilt_sigma must be >= 0, got -0.001"),
    (simulate, ["--manifest", "{loose_bus}", *SIM[2:], "--out", "{tmp}/x.npz"],
     "uncertainty.bus_inertia_sigma 0.5 is above 0.1"),
    (simulate, ["--manifest", "{unknown_error}", *SIM[2:], "--out", "{tmp}/x.npz"], "bus_mass_sigma"),
    (excite, ["pitch", "--slots", "1", "--budget-s", "5", "--out", "{run}", "--overwrite", "--scenario", "{a3_zero}"],
     "reward.a3 must be > 0"),
    (design, ["--max-slots", "1", "--starts", "1", "--iterations", "1", "--out", "{run}"], "already holds"),
    (design, ["--max-slots", "1", "--out", "{run}", "--overwrite", "--scenario", "{gamma_subnormal}"],
     "classifier.gamma must be finite and at most 1e+09 in magnitude, not subnormal"),
    # vecsim.physics.simulate's strict JSON
    (simulate, [*SIM[:5], "{nan_json}", "--out", "{tmp}/x.npz"], "NaN is not a number in strict JSON"),
    (simulate, [*SIM[:5], "{twice_json}", "--out", "{tmp}/x.npz"], "the key 'duration' is given twice in one object"),
    # eval.identify
    (identify, [*CLASSIFY, "{huge_rates}"], "is beyond 10 rad/s, above the measurement range of spacecraft rate gyros"),
    (identify, [*CLASSIFY, "{huge_rates}", "--method", "likelihood"], "is beyond 10 rad/s"),
    (identify, [*CLASSIFY, "{deg_rates}"], "what deployer's actuators reach in the recording"),
    (identify, [*CLASSIFY, "{deg_rates}", "--method", "likelihood"], "what deployer's actuators reach"),
    (identify, ["classify", "--classifier", "{checkpoint}", "--telemetry", "{telemetry}"],
     "it is a training checkpoint (checkpoint.pt), not a classifier"),
    (identify, [*FIT, "--duration", "20", "--gamma", "5e-324"], "argument --gamma: must be at least 1e-06"),
    (identify, [*FIT, "--duration", "20", "--rate-scale", "5e-324"], "argument --rate-scale: must be at least 0.001"),
    (identify, [*FIT, "--duration", "20", "--labels", "a\x1b[31m", "a", "b", "b"], "a configuration name is printable text"),
    (identify, ["fit", "--telemetry", "{telemetry}", "{telemetry}", "{telemetry}", "{telemetry}", "--labels", "a", "a", "b",
                "b", "--duration", "20", "--out", "{tmp}/c.pt"], "--telemetry: {telemetry} is given twice"),
    (identify, ["fit", "--telemetry", "{tel1}", "{copy_of_tel1}", "{tel3}", "{tel4}", "--labels", "a", "a", "b",
                "b", "--duration", "20", "--out", "{tmp}/c.pt"], "two of the responses are identical"),
    (identify, ["fit", "--telemetry", "{tel1}", "{tel2}", "--labels", "a", "a", "--duration", "20", "--out", "{tmp}/c.pt"],
     "a classifier tells configurations apart, so it needs at least 2; got only 'a'"),
    (identify, [*FIT[:-1], "{run}/classifier.pt", "--duration", "20"], "classifier.pt is a file of the run in"),
    (identify, [*FIT[:-1], "{run}/classifier.pt", "--duration", "20", "--overwrite"], "classifier.pt is a file of the run in"),
    (identify, [*FIT[:-1], "{checkpoint}", "--duration", "20"], "--out {checkpoint} exists: give --overwrite"),
    (identify, [*FIT, "--duration", "5", "--sample-hz", "1e8"], "5e+08 classifier samples; at most 100,000"),
    (identify, [*FIT, "--duration", "1e9", "--sample-hz", "2"], "2e+09 classifier samples; at most 100,000"),
    (identify, [*FIT, "--duration", "1e308"], "argument --duration: must be at most 1e+09"),
    (identify, [*FIT, "--duration", "20", "--sample-hz", "5e-324"], "argument --sample-hz: must be at least 2.23e-308"),
    (identify, [*CLASSIFY, "{adir}"], "argument --telemetry: {adir} is a directory"),
    (identify, [*CLASSIFY, "{R0}"], "holds no series"),
    (identify, [*CLASSIFY, "{bigfield}"], "not a readable telemetry CSV (field larger than field limit"),
    (identify, [*CLASSIFY, "{complex}"], "holds complex128 values, not real numbers"),
    (identify, ["classify", "--classifier", "{no_centers}", "--telemetry", "{telemetry}"], "must be one or more and distinct"),
    (identify, ["classify", "--classifier", "{same_names}", "--telemetry", "{telemetry}"], "must be one or more and distinct"),
    (identify, ["classify", "--classifier", "{format_true}", "--telemetry", "{telemetry}"], "not a classifier of this tool (format True)"),
    (identify, ["classify", "--classifier", "{gamma_huge}", "--telemetry", "{telemetry}"], "gamma must be in [1e-06, 1e+06], got 1e+300"),
    (identify, ["classify", "--classifier", "{seed_bad}", "--telemetry", "{telemetry}"], "calibration seed must be an integer"),
    (identify, [*FIT, "--duration", "20", "--labels", "", "a", "b", "b"], "a configuration name must not be empty"),
    (identify, ["fit", "--telemetry", "{tel1}", "{tel2}", "{tel3}", "{tel4}", "--labels", "a", "a", "b", "b", "--out",
                "/sys/x.pt", "--duration", "20"], "cannot"),  # fmt: skip
    (identify, [*CLASSIFY, "{latin1_csv}"], "not a text file in UTF-8"),
    (identify, [*CLASSIFY, "{corrupt_npz}"], "not an npz archive (numpy.savez writes a zip file)"),
    (identify, [*CLASSIFY, "{text_npz}"], "not an npz archive (numpy.savez writes a zip file)"),
    (identify, [*CLASSIFY, "{two_npz}"], "have 2 components a sample, not 3 (x, y, z)"),
    (identify, [*CLASSIFY, "{object_npz}"], "not a readable npz of telemetry"),
    (identify, [*CLASSIFY, "{string_npz}"], "t holds <U3 values, not real numbers"),
    (identify, [*CLASSIFY, "{four_npz}"], "omega_measured (T, 3) or (R, T, 3)"),
    (identify, ["classify", "--classifier", "{no_keys}", "--telemetry", "{telemetry}"],
     "not a classifier of this tool ('barycenters')"),
    (identify, ["classify", "--classifier", "{gamma0}", "--telemetry", "{telemetry}"],
     "not a classifier of this tool (gamma must be > 0"),
    (identify, ["classify", "--classifier", "{hz0}", "--telemetry", "{telemetry}"],
     "not a classifier of this tool (sample_hz must be > 0"),
    (identify, ["classify", "--classifier", "{few_names}", "--telemetry", "{telemetry}"],
     "3 barycenters need as many configuration names"),
    (identify, ["classify", "--classifier", "{binary}", "--telemetry", "{telemetry}"], "not a classifier of this tool"),
    (identify, [*FIT, "--duration", "0"], "argument --duration: must be a finite number > 0, got '0'"),
    (identify, [*FIT, "--duration", "-5"], "argument --duration: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "nan"], "argument --duration: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "20.5"], "--duration 20.5 s is not a whole number of classifier samples"),
    (identify, [*FIT, "--duration", "20", "--sample-hz", "0"], "argument --sample-hz: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "20", "--gamma", "0"], "argument --gamma: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "20", "--gamma", "-1"], "argument --gamma: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "20", "--rate-scale", "0"], "argument --rate-scale: must be a finite number > 0"),
    (identify, [*FIT, "--duration", "20", "--rate-scale", "nan"], "argument --rate-scale: must be a finite"),
    (identify, [*FIT[:-1], "{afile}/c.pt", "--duration", "20"], "{afile} is a file, not a folder"),
    (identify, [*FIT[:-1], "{adir}", "--duration", "20"], "argument --out: {adir} must end in .pt"),
    # eval.robustness and eval.plots
    (robustness, ["--run", "{run}", "--multipliers", "nan"], "argument --multipliers: must be finite numbers > 0"),
    (robustness, ["--run", "{run}", "--multipliers", "1,two"], "must be comma-separated numbers, got '1,two'"),
    (robustness, ["--run", "{run}", "--multipliers", "0,1"], "must be finite numbers > 0"),
    (robustness, ["--run", "{run}", "--seeds", "0"], "argument --seeds: must be an integer >= 1"),
    (robustness, ["--run", "{run}", "--multipliers", "1,5e-324"], "must each be in [0.001, 1000]"),
    (robustness, ["--run", "{run}", "--multipliers", "1e300"], "must each be in [0.001, 1000]"),
    (robustness, ["--run", "{adir}"], "lacks ['config.json', 'classifier.pt', 'best_sequence.json']"),
    (robustness, ["--run", "{run}", "--out", "{afile}"], "argument --out: {afile} is a file, not a folder"),
    (plots, ["--run", "{run}", "--realisations", "0"], "argument --realisations: must be an integer >= 1"),
    (plots, ["--run", "{run}", "--realisations", "1000000"], "3,000,000 spacecraft; at most"),
    (baselines, ["--population", "100000", "--evals", "10"], "30,000,000 spacecraft"),
    (plots, ["--run", "{afile}"], "argument --run: {afile} is a file, not a folder"),
    (plots, ["--run", "{run}", "--prefix", "../x"], "a file name prefix (printable, no path, at most 100 characters)"),
    # eval.baselines
    (baselines, ["--manifest", "{binary}"], "not a text file in UTF-8"),
    (baselines, ["--manifest", "nowhere"], "is neither a file nor a shipped manifest"),
    (baselines, ["--run", "{adir}"], "lacks ['config.json', 'best_sequence.json']"),
    (baselines, ["--run", "{run}", "--manifest", "deployer6"], "--manifest deployer6: the run"),
    (baselines, ["--budget-steps", "0"], "argument --budget-steps: must be an integer >= 1"),
    (baselines, ["--score-envs", "0"], "argument --score-envs: must be an integer >= 1"),
    # eval.bench and eval.bench.compare_softdtw
    (bench, ["sim", "--manifest", "{same_name}"], "have the same name 'A'"),
    (bench, ["sim", "--batches", "16,0"], "argument --batches: must be finite numbers > 0, got '16,0'"),
    (bench, ["sim", "--device", "gpu0"], "'gpu0' is not a torch device"),
    (bench, ["sim", "--threads", "0"], "argument --threads: must be an integer >= 1"),
    (bench, ["env", "--scenario", "sprint", "--num-envs", "1", "--steps", "1"], "unknown scenario 'sprint'"),
    (bench, ["train", "--budget-s", "0"], "argument --budget-s: must be a finite number > 0"),
    (compare, ["--gamma", "0"], "argument --gamma: must be a finite number > 0, got '0'"),
    (compare, ["--threads", "0"], "argument --threads: must be an integer >= 1, got '0'"),
    (compare, ["--cases", "random,random"], "names a case twice"),
    (bench, ["sim", "--threads", "100000"], "argument --threads: must be at most 1024, got '100000'"),
    (compare, ["--repeats", "0"], "argument --repeats: must be an integer >= 1, got '0'"),
    (compare, ["--cases", "nope"], "unknown case(s) ['nope']"),
    (compare, ["--cases", ","], "--cases names no case"),
    (compare, ["--gamma", "1e300"], "argument --gamma: must be at most 1e+06"),
    (compare, ["--seed", "-1"], "argument --seed: must be in 0..2147483647"),
    (bench, ["sim", "--seconds", "0.05"], "--seconds 0.05 is less than one simulation step"),
    (bench, ["sim", "--seconds", "1e300"], "argument --seconds: must be at most 3600"),
    (bench, ["sim", "--batches", "1000000000"], "must be at most 1,000,000 spacecraft"),
    (bench, ["env", "--steps", "100000000"], "argument --steps: must be at most 1000"),
    (bench, ["env", "--num-envs", "100000000", "--steps", "1"], "spacecraft; at most 1,000,000"),
]  # fmt: skip


@pytest.mark.parametrize(
    "main, argv, message",
    CASES,
    ids=[f"{m.__module__.split('.')[-1]}-{k}" for k, (m, _, _) in enumerate(CASES)],
)
def test_bad_input_is_refused_by_name(bad, main, argv, message):
    before = checksum(Path(bad["run"]))
    code, _, err = run_command(main, [a.format(**bad) for a in argv])
    assert code == 2, err
    assert message.format(**bad) in err, err
    assert "Traceback" not in err
    assert checksum(Path(bad["run"])) == before  # the run the commands read is untouched


def test_a_bom_csv_is_read_as_a_spreadsheet_writes_it(bad, tmp_path):
    csv = tmp_path / "bom.csv"
    csv.write_bytes(b"\xef\xbb\xbf" + Path(bad["telemetry"]).read_bytes())
    code, out, err = run_command(identify, ["classify", "--run", bad["run"], "--telemetry", str(csv)])
    assert code == 0 and "configuration:" in out, err


def test_classify_json_is_strict(bad):
    """A classifier of one configuration has no margin: JSON null, not Infinity."""
    one = torch.load(Path(bad["run"]) / "classifier.pt", weights_only=True)
    one.update(configurations=one["configurations"][:1], barycenters=one["barycenters"][:1])
    path = Path(bad["tmp"]) / "one.pt"
    torch.save(one, path)
    code, out, err = run_command(identify, ["classify", "--classifier", str(path), "--telemetry", bad["telemetry"],
                                            "--json"])  # fmt: skip
    assert code == 0, err
    assert (
        json.loads(out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))["margin"]
        is None
    )


def test_training_into_a_finished_run_is_refused_and_changes_nothing(bad, tmp_path):
    """Without --resume or --overwrite the run stays as it was; a refused --resume (other
    settings) does not rewrite its config.json; --overwrite starts afresh."""
    out = tmp_path / "run"
    assert run_command(train, [*TRAIN, "--out", str(out)])[0] == 0
    before = checksum(out)
    code, _, err = run_command(train, [*TRAIN, "--out", str(out)])
    assert code == 2 and "give --resume to continue that run, --overwrite to replace it" in err
    code, _, err = run_command(train, [*TRAIN, "--out", str(out), "--resume", "--num-envs", "4"])
    assert code == 2 and "saved with other settings (num_envs " in err
    assert checksum(out) == before
    (out / "tb" / "stale").write_text("an old event file")
    assert run_command(train, [*TRAIN, "--out", str(out), "--overwrite"])[0] == 0
    assert not (out / "tb" / "stale").exists() and (out / "summary.json").exists()


def test_run_files_of_different_manifests_are_refused(bad, tmp_path):
    """config.json that names another manifest than the classifier's: the eval commands refuse to
    simulate one against the other, which would report an accuracy of another spacecraft."""
    import shutil

    run = tmp_path / "mixed"
    shutil.copytree(bad["run"], run)
    config = json.loads((run / "config.json").read_text())
    config["manifest"] = str(resolve_config_path("deployer6"))
    (run / "config.json").write_text(json.dumps(config))
    for main in (robustness, plots):
        code, _, err = run_command(main, ["--run", str(run)])
        assert code == 2 and "not the files of one run" in err, err
    for method in ("softdtw", "lsq", "likelihood"):  # every method, soft-DTW included
        args = ["classify", "--run", str(run), "--telemetry", bad["R0"], "--method", method]
        code, _, err = run_command(identify, args)
        assert code == 2 and "not the files of one run" in err, (method, err)


@pytest.mark.slow
def test_ctrl_c_in_training_says_how_to_resume(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "agents.train", *TRAIN, "--total-frames", "100000", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 900  # the state the test needs is a checkpoint, however loaded the machine
    while not (out / "checkpoint.pt").exists() and proc.poll() is None:
        if time.time() > deadline:
            proc.kill()
            pytest.fail("no checkpoint within 900 s")
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted at update ")
    assert "--resume continues from update" in err


def test_ctrl_c_swallowed_inside_the_compiled_step_is_raised_again(deployer):
    """A KeyboardInterrupt dropped where it was raised (as a torch.compile guard drops it) comes
    back at the next fused simulator step, until the loop has caught one; then no more, and the
    old handler returns. Without a Ctrl-C, nothing is raised."""
    from agents.interrupt import reliable_interrupt
    from vecsim.episodes.core import DeployerCore
    from vecsim.inputs.scenario import load_scenario

    core = DeployerCore(deployer, load_scenario("speed"), 2, seed=0)
    core.reset()
    action = torch.zeros(2, core.layout.size, dtype=torch.float64)
    before, swallowed = signal.getsignal(signal.SIGINT), 0
    with reliable_interrupt() as interrupt:
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            swallowed += 1
        with pytest.raises(KeyboardInterrupt):
            core.advance(action)
        assert interrupt.caught()  # it says Ctrl-C was pressed
        core.advance(action)  # no more after the catch
    assert swallowed == 1 and signal.getsignal(signal.SIGINT) is before
    with reliable_interrupt() as interrupt:
        core.advance(action)
        assert not interrupt.caught()


@pytest.mark.parametrize(
    "module, argv",
    [
        ("vecsim.physics.simulate", [*SIM, "--out", "x"]),
        ("agents.train", ["--num-envs", "0"]),
        ("eval.identify", ["classify", "--run", "nowhere", "--telemetry", "x.csv"]),
        ("eval.robustness", ["--run", "nowhere"]),
        ("eval.plots", ["--run", "nowhere"]),
        ("eval.baselines", ["--evals", "0"]),
        ("eval.bench", ["sim", "--threads", "0"]),
        ("eval.bench.compare_softdtw", ["--gamma", "-1"]),
    ],
)
def test_every_command_as_python_dash_m(module, argv, tmp_path):
    """The same refusals through ``python -m``: exit status 2, one error, no traceback."""
    done = subprocess.run([sys.executable, "-m", module, *argv], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2 and "error:" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_overwrite_keeps_the_old_run_when_the_new_settings_are_refused(bad, tmp_path):
    import shutil

    run = tmp_path / "old"
    shutil.copytree(bad["run"], run)
    before = checksum(run)
    code, _, err = run_command(train, [*TRAIN, "--out", str(run), "--overwrite", "--scenario", bad["hz03"]])
    assert code == 2 and "classifier.sample_hz 0.3" in err and checksum(run) == before


def test_damaged_checkpoint_internals_are_refused_by_name(tmp_path):
    out = tmp_path / "run"
    assert run_command(train, [*TRAIN, "--out", str(out)])[0] == 0
    good = torch.load(out / "checkpoint.pt", weights_only=True)
    for key, value, message in (("frames", "x", "are not counts"), ("actor", {}, "damaged networks"),
                                ("torch_rng", torch.zeros(3), "damaged random streams")):  # fmt: skip
        torch.save({**good, key: value}, out / "checkpoint.pt")
        code, _, err = run_command(train, [*TRAIN, "--out", str(out), "--resume", "--total-frames", "16"])
        assert code == 2 and message in err and "Traceback" not in err, err


def test_mixed_run_files_are_refused(bad, tmp_path):
    """Another run's sequence beside a classifier, or a metrics.csv that is not one."""
    import shutil

    run = tmp_path / "mixed"
    shutil.copytree(bad["run"], run)
    (run / "best_sequence.json").write_text(json.dumps([{"thrusters": [1, 0, 0, 0, 0, 0]}]))
    for main in (robustness, plots):
        code, _, err = run_command(main, ["--run", str(run)])
        assert code == 2 and "is not the sequence that" in err, err
    shutil.copy(Path(bad["run"]) / "best_sequence.json", run / "best_sequence.json")
    (run / "metrics.csv").write_bytes(b"garbage\x00\n1,2\n")
    code, _, err = run_command(plots, ["--run", str(run)])
    assert code == 2 and "not a metrics file of this trainer" in err, err
