"""A run's folder names the shipped manifest and scenario by name, so that it works wherever it
is copied; folders written with absolute paths still read, and still resume."""

import dataclasses
import json
import shutil

import torch

from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.config import RunConfig, make_run_config
from agents.run_folder import load_run
from vecsim.inputs.manifest import config_reference, load_manifest, resolve_config_path
from vecsim.inputs.scenario import load_scenario


def test_config_reference_names_shipped_files_and_keeps_other_paths(tmp_path):
    speed = load_scenario("speed").source
    assert config_reference(resolve_config_path("deployer6")) == "deployer6"
    assert config_reference(speed, "scenario") == "speed"
    own = tmp_path / "deployer6.toml"  # a user's copy is not the shipped file, whatever its name
    shutil.copy(resolve_config_path("deployer6"), own)
    assert config_reference(own) == str(own.resolve())
    assert config_reference("deployer6") == "deployer6"  # a name stays a name
    gone = "/elsewhere/configs/deployer6.toml"  # a file that is not here is left as it is
    assert config_reference(gone) == gone


def test_a_run_folder_holds_names_and_works_when_moved(run_dir, tmp_path):
    config = json.loads((run_dir / "config.json").read_text())
    assert (config["manifest"], config["scenario"]) == ("deployer", "speed")
    calibration = torch.load(run_dir / "classifier.pt", weights_only=True)["calibration"]
    assert (calibration["manifest"], calibration["scenario"]) == ("deployer", "speed")
    moved = shutil.copytree(run_dir, tmp_path / "elsewhere" / "run")
    run = load_run(moved)
    assert run.manifest.name == "deployer" and run.scenario.name == "speed"
    assert run.classifier.configurations == [c.name for c in run.manifest.configurations]


def test_a_run_written_with_absolute_paths_still_reads_and_resumes(run_dir, tmp_path):
    """config.json and the checkpoint of a run from before: the shipped files by absolute path.
    They read as the same configuration, --resume's check accepts the checkpoint, and load_run
    accepts the classifier's absolute scenario path against config.json's name."""
    config = make_run_config(manifest="deployer6", scenario="fuel")
    old = dataclasses.replace(
        config, manifest=str(resolve_config_path("deployer6")), scenario=load_scenario("fuel").source
    )
    assert old.to_dict() != config.to_dict() and RunConfig.from_dict(old.to_dict()) == config
    networks = {"actor": {}, "critic": {}, "optimizer": {}}
    save_checkpoint(tmp_path / "checkpoint.pt", 3, 96, networks, None, old)
    assert load_checkpoint(tmp_path / "checkpoint.pt", config)["update"] == 3
    state = torch.load(run_dir / "classifier.pt", weights_only=True)
    state["calibration"]["scenario"] = load_scenario("speed").source
    torch.save(state, run_dir / "classifier.pt")
    assert load_run(run_dir).scenario.name == "speed"


def test_a_folder_named_like_a_shipped_file_does_not_hide_it(tmp_path, monkeypatch):
    """A run's --out named fuel/ in the working directory: the name still means the shipped file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fuel").mkdir()
    (tmp_path / "deployer6").mkdir()
    assert load_scenario("fuel").source == str(resolve_config_path("scenarios/fuel"))
    assert load_manifest("deployer6").name == "deployer6"
    config = make_run_config(manifest="deployer6", scenario="fuel")
    assert (config.manifest, config.scenario) == ("deployer6", "fuel")


def test_a_relative_manifest_is_recorded_absolute_and_reads_from_anywhere(tmp_path, monkeypatch):
    own = tmp_path / "mine.toml"
    shutil.copy(resolve_config_path("deployer"), own)
    monkeypatch.chdir(tmp_path)
    config = make_run_config(manifest="mine.toml")
    assert config.manifest == str(own.resolve())
    monkeypatch.chdir(tmp_path.parent)
    assert RunConfig.from_dict(config.to_dict()) == config
    assert load_manifest(config.manifest).name == load_manifest("deployer").name
