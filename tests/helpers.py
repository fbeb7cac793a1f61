"""What the tests share besides fixtures (those are in conftest.py): the flags of a tiny training,
a command run in this process, a folder's checksum, a noise-free manifest and a run folder made
without training."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
from pathlib import Path

ROOT = Path(__file__).parents[1]
SEQUENCE = ROOT / "configs" / "sequences" / "thrusters4.json"  # four thruster slots of the deployer

# a tiny training over two collector workers (agents.collectors, agents.distributed)
TWO_COLLECTORS = {"num_envs": 4, "num_collectors": 2, "total_frames": 48, "batch_size": 8, "n_epochs": 2,
                  "eval_envs": 2}  # fmt: skip


def training_flags(out=None, *extra: str, **sizes) -> list[str]:
    """Flags of a tiny ``agents.train`` run (2 environments, 4 steps, batches of 4, 8 frames, no
    progress bar): ``sizes`` override those or add flags by name (``eval_envs=2`` is
    ``--eval-envs 2``, ``resume=True`` is ``--resume``), then ``--out out`` and ``extra``."""
    flags = {"num_envs": 2, "n_steps": 4, "batch_size": 4, "total_frames": 8, **sizes}
    argv = []
    for name, value in flags.items():
        flag = "--" + name.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    argv.append("--no-progress")
    if out is not None:
        argv += ["--out", str(out)]
    return [*argv, *extra]


def run_command(main, argv) -> tuple[int, str, str]:
    """Exit status, stdout and stderr of a command run in this process (argparse's SystemExit
    included; any other exception fails the test with its traceback)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue(), err.getvalue()


def checksum(folder: Path) -> str:
    """sha256 over the names and contents of everything under ``folder``."""
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*")):
        digest.update(str(path.relative_to(folder)).encode())
        if path.is_file():
            digest.update(path.read_bytes())
    return digest.hexdigest()


def noiseless(manifest):
    """The manifest with every noise sigma at zero: a perfect gyro and nominal actuators."""
    noise = {f.name: 0.0 for f in dataclasses.fields(manifest.noise) if f.name != "omega0_sigma"}
    return dataclasses.replace(
        manifest,
        gyro=dataclasses.replace(manifest.gyro, noise_sigma=0.0, bias_sigma=0.0),
        noise=dataclasses.replace(manifest.noise, **noise),
    )


def make_run_dir(path: Path) -> Path:
    """A training output folder without training, in ``path``: the four-slot thruster sequence as
    the best sequence, its classifier (6 realisations), the speed scenario's config and two
    metric rows."""
    from agents.config import make_run_config
    from agents.metrics import write_metrics
    from vecsim.episodes.calibration import calibrate_classifier
    from vecsim.inputs.manifest import load_manifest
    from vecsim.inputs.scenario import load_scenario
    from vecsim.inputs.sequence import load_sequence, sequence_to_json

    manifest = load_manifest("deployer")
    sequence = load_sequence(SEQUENCE, manifest)
    (path / "config.json").write_text(json.dumps(make_run_config().to_dict()))
    (path / "best_sequence.json").write_text(json.dumps(sequence_to_json(sequence, manifest)))
    classifier = calibrate_classifier(manifest, load_scenario("speed"), sequence, realisations=6)
    classifier.save(path / "classifier.pt")
    row = dict.fromkeys(
        ["episodes", "mean_final_f1", "success_rate", "mean_episode_slots", "mean_thruster_cost",
         "mean_wheel_cost", "loss_objective", "loss_critic", "loss_entropy", "clip_fraction", "eval_return",
         "eval_f1", "eval_slots", "eval_thruster_on_time_s", "eval_wheel_energy_j", "candidate_return"], 0.5
    )  # fmt: skip
    row["candidate"] = 0
    rows = [{"update": 1, "frames": 32768, "mean_episode_reward": -6.0, **row},
            {"update": 2, "frames": 65536, "mean_episode_reward": -5.0, **row}]  # fmt: skip
    write_metrics(path / "metrics.csv", rows)
    return path
