"""A run's folder loses nothing: an overwrite keeps the old run until the new one stands, a kill
at any step is undone by the next command, and a run whose parts do not belong together is
refused by name; a folder names the shipped manifest and scenario by name, so that it works
wherever it is copied, and folders written with absolute paths still read and resume."""

import dataclasses
import json
import os
import shutil
import signal
from pathlib import Path

import pytest
import torch

import agents.trainer
from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.config import RunConfig, make_run_config
from agents.run_folder import (
    ASIDE,
    DISCARDING,
    MARK,
    MOVING,
    RESTORING,
    RunError,
    RunFolder,
    load_run,
    recover,
)
from agents.train import main as train
from eval.excite import main as excite
from tests.helpers import checksum, run_command, training_flags
from vecsim.inputs.cli import UsageError
from vecsim.inputs.manifest import load_manifest, resolve_config_path
from vecsim.inputs.scenario import load_scenario


@pytest.fixture
def elsewhere(tmp_path_factory):
    return tmp_path_factory.mktemp("elsewhere")


@pytest.fixture
def old_run(run_dir, elsewhere):
    """The conftest run folder with a checkpoint-like file, a ``best/`` that is a link to a folder
    elsewhere (which must never be touched) and a file of the user's own."""
    (run_dir / "checkpoint.pt").write_bytes(b"the old run's checkpoint")
    target = elsewhere
    (target / "keep.txt").write_text("not the run's")
    (run_dir / "best").symlink_to(target, target_is_directory=True)
    (run_dir / "notes.txt").write_text("the user's own notes")
    return run_dir


def test_a_folder_that_holds_files_needs_overwrite(old_run):
    before = checksum(old_run)
    with pytest.raises(UsageError, match="already holds .*give --resume to continue that run, --overwrite"):
        with RunFolder(old_run, resumable=True):
            pytest.fail("never entered")
    with pytest.raises(UsageError, match="already holds .*: give --overwrite to replace it"):
        RunFolder(old_run).check()  # a command without --resume does not offer it
    assert checksum(old_run) == before


def test_a_failing_overwrite_puts_the_old_run_back_link_included(old_run, elsewhere):
    before, outside = checksum(old_run), checksum(elsewhere)
    folder = RunFolder(old_run, overwrite=True)
    with pytest.raises(ValueError, match="Y contain NaN"):
        with folder:
            assert not (old_run / "classifier.pt").exists() and (old_run / ASIDE / "classifier.pt").exists()
            (old_run / "config.json").write_text("the new run's")
            (old_run / "tb").mkdir()
            raise ValueError("Y contain NaN or infinite values")
    assert folder.restored and checksum(old_run) == before and (old_run / "best").is_symlink()
    assert checksum(elsewhere) == outside


def test_an_overwrite_that_stands_removes_the_old_run_and_nothing_else(old_run, elsewhere):
    with RunFolder(old_run, overwrite=True) as folder:
        (old_run / "config.json").write_text("new")
        folder.stand()
        assert not os.path.lexists(old_run / ASIDE) and not os.path.lexists(old_run / DISCARDING)
        (old_run / "summary.json").write_text("new")
    assert sorted(os.listdir(old_run)) == ["config.json", "notes.txt", "summary.json"]
    assert (elsewhere / "keep.txt").read_text() == "not the run's"  # the link's target stays


@pytest.mark.parametrize("step", [MOVING, ASIDE, RESTORING, DISCARDING])
def test_a_kill_at_any_step_of_an_overwrite_is_undone_by_the_next_command(old_run, step):
    """The folder as a kill at each step leaves it; recover() brings back the old run, or, once the
    new one stood, deletes the old."""
    old = checksum(old_run)
    aside = old_run / step
    aside.mkdir()
    (aside / MARK).write_text("as RunFolder marks it")
    if step == MOVING:  # killed halfway through moving the old files aside
        for name in ("classifier.pt", "best"):
            os.rename(old_run / name, aside / name)
    elif step in (ASIDE, RESTORING):
        for name in (
            "config.json",
            "best_sequence.json",
            "classifier.pt",
            "metrics.csv",
            "checkpoint.pt",
            "best",
        ):
            os.rename(old_run / name, aside / name)
        if step == ASIDE:  # the new run's first files, which never stood
            (old_run / "config.json").write_text("the new run's")
            (old_run / "tb").mkdir()
    else:  # the new run stood; killed while the old one was deleted
        (aside / "classifier.pt").write_text("the replaced run's")
    note = recover(old_run)
    if step == DISCARDING:
        assert note is None and not aside.exists() and checksum(old_run) == old
    else:
        assert "put back the run that an interrupted --overwrite had moved aside" in note
        assert checksum(old_run) == old


@pytest.mark.parametrize("step", [MOVING, ASIDE, RESTORING, DISCARDING])
def test_a_step_name_that_is_not_a_folder_of_ours_is_refused_and_kept(old_run, step):
    """A file, or a folder of the user's (no mark), under a step's name is never emptied or
    deleted, and the run beside it is left as it is; an empty one is a kill before the mark."""
    (old_run / step).write_text("planted")
    with pytest.raises(UsageError, match=rf"{step} is not a folder this tool made"):
        RunFolder(old_run, overwrite=True).check()
    (old_run / step).unlink()
    (old_run / step).mkdir()
    (old_run / step / "summary.json").write_text('{"mine": 1}')
    before = checksum(old_run)
    with pytest.raises(UsageError, match=rf"{step} is not a folder this tool made \(it lacks {MARK}\)"):
        RunFolder(old_run, resume=True).check()
    assert checksum(old_run) == before
    (old_run / step / "summary.json").unlink()
    assert recover(old_run) is None and not (old_run / step).exists()


def test_a_resume_refuses_a_link_among_the_run_files(run_dir, elsewhere):
    (run_dir / "checkpoint.pt").write_bytes(b"a checkpoint")
    (run_dir / "best").mkdir()
    (run_dir / "best" / "classifier.pt").symlink_to(elsewhere / "other.pt")
    with pytest.raises(UsageError, match=r"--resume: .*best/classifier.pt is a symbolic link \(to "):
        RunFolder(run_dir, resume=True).check()
    os.unlink(run_dir / "best" / "classifier.pt")
    os.rename(run_dir / "config.json", elsewhere / "config.json")
    (run_dir / "config.json").symlink_to(elsewhere / "config.json")
    with pytest.raises(UsageError, match=r"--resume: .*config.json is a symbolic link"):
        RunFolder(run_dir, resume=True).check()


def test_a_failing_new_run_leaves_nothing_behind(tmp_path):
    out = tmp_path / "new"
    with pytest.raises(RuntimeError), RunFolder(out):
        (out / "config.json").write_text("the new run's")
        raise RuntimeError("the first update failed")
    assert not out.exists()
    (out / "sub").mkdir(parents=True)
    with pytest.raises(RuntimeError), RunFolder(out / "sub"):
        (out / "sub" / "tb").mkdir()
        raise RuntimeError("the first update failed")
    assert sorted(os.listdir(out)) == ["sub"] and not os.listdir(out / "sub")  # it was there before


def test_what_cannot_be_moved_aside_is_refused_before_anything_moves(old_run, monkeypatch):
    before, real = checksum(old_run), os.rename

    def refuse(source, target):
        if Path(source).name == "metrics.csv":
            raise PermissionError(13, "Permission denied", str(source))
        real(source, target)

    monkeypatch.setattr(os, "rename", refuse)
    with pytest.raises(UsageError, match=r"cannot move .*metrics.csv aside \(Permission denied\); nothing"):
        with RunFolder(old_run, overwrite=True):
            pytest.fail("never entered")
    assert checksum(old_run) == before


def test_training_overwrite_that_fails_in_its_first_update_keeps_the_old_run(old_run, monkeypatch):
    """The failure of the report: a scenario that only fails once training has started (here the
    candidates' scoring raises what scikit-learn raised on a subnormal gamma)."""
    before = checksum(old_run)

    def fail(*args, **kwargs):
        raise ValueError("Input Y contain NaN or infinite values")

    monkeypatch.setattr(agents.trainer, "score_candidates", fail)
    code, _, err = run_command(train, training_flags(old_run, overwrite=True))
    assert code == 2 and "Y contain NaN" in err and "is kept in" in err and "Traceback" not in err, err
    assert checksum(old_run) == before


def test_training_overwrite_stopped_before_its_first_checkpoint_keeps_the_old_run(old_run, monkeypatch):
    before = checksum(old_run)

    def press(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(agents.trainer, "score_candidates", press)
    code, _, err = run_command(train, training_flags(old_run, overwrite=True))
    assert code == 130 and "no checkpoint was written yet" in err and "is kept in" in err, err
    assert checksum(old_run) == before


def test_sigterm_stops_training_as_ctrl_c_does(tmp_path, monkeypatch):
    """SIGTERM after the first checkpoint: exit status 143, and the message says how to resume."""
    real = agents.trainer.update_line

    def line_then_terminate(*args, **kwargs):  # the update's line comes after its checkpoint
        signal.raise_signal(signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(agents.trainer, "update_line", line_then_terminate)
    out = tmp_path / "run"
    code, _, err = run_command(train, training_flags(out, total_frames=32))
    assert code == 143 and "stopped by SIGTERM at update 1; --resume continues from update 1" in err, err
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the command's handlers are gone


def test_a_resume_refuses_what_no_longer_belongs_to_its_run(tmp_path):
    """A scenario file edited since the run started, or a metrics.csv that lost rows."""
    scenario = tmp_path / "mine.toml"
    shutil.copy(resolve_config_path("scenarios/speed"), scenario)
    out = tmp_path / "run"
    assert run_command(train, training_flags(out, scenario=scenario))[0] == 0
    before = checksum(out)
    scenario.write_text(scenario.read_text().replace("a1 = 0.1 ", "a1 = 0.9 "))
    code, _, err = run_command(train, training_flags(out, scenario=scenario, resume=True, total_frames=16))
    assert code == 2 and f"the scenario {scenario} has changed since the run started" in err, err
    assert checksum(out) == before
    scenario.write_text(scenario.read_text().replace("a1 = 0.9 ", "a1 = 0.1 ") + "\n# a comment\n")
    (out / "metrics.csv").unlink()  # a comment changes no content; a lost metrics file is refused
    before = checksum(out)
    code, _, err = run_command(train, training_flags(out, scenario=scenario, resume=True, total_frames=16))
    assert code == 2 and "metrics.csv does not hold a row for every update up to 1 (8 frames)" in err, err
    assert checksum(out) == before  # no summary that says otherwise


def test_excitation_over_a_trained_run_needs_overwrite_and_keeps_it_on_failure(old_run):
    before = checksum(old_run)
    args = ["pitch", "--slots", "1", "--budget-s", "5", "--realisations", "2", "--out", str(old_run)]
    code, _, err = run_command(excite, args)
    assert code == 2 and "already holds" in err and "--overwrite" in err and checksum(old_run) == before
    code, _, err = run_command(excite, [*args, "--overwrite", "--scenario", "nowhere"])
    assert code == 2 and "unknown scenario 'nowhere'" in err and checksum(old_run) == before
    code, out, err = run_command(excite, [*args, "--overwrite"])
    assert code == 0, err
    assert load_run(old_run).sequence.actions.shape[0] == 1 and (old_run / "notes.txt").exists()
    assert not (old_run / "checkpoint.pt").exists() and not os.path.lexists(old_run / "best")


def test_a_classifier_of_another_manifest_with_the_same_names_is_refused(run_dir, tmp_path):
    """Other payload masses, the same configuration names: the classifier's recorded manifest
    content differs from config.json's."""
    state = torch.load(run_dir / "classifier.pt", weights_only=True)
    state["calibration"]["manifest_digest"] = "0123456789abcdef"
    torch.save(state, run_dir / "classifier.pt")
    with pytest.raises(RunError, match="calibrated on a manifest of other content"):
        load_run(run_dir)


def test_a_classifier_in_place_of_a_checkpoint_is_named_so(run_dir, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    shutil.copy(run_dir / "classifier.pt", out / "checkpoint.pt")
    code, _, err = run_command(train, training_flags(out, resume=True))
    assert code == 2 and "a classifier (classifier.pt), not a checkpoint" in err, err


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


def test_a_part_of_a_run_is_not_a_run_folder(run_dir):
    """``--out RUN/best --overwrite`` would replace the run's best networks with a whole run."""
    (run_dir / "best").mkdir()
    (run_dir / "best" / "checkpoint.pt").write_bytes(b"the best update's networks")
    before = checksum(run_dir)
    link = run_dir.parent / f"{run_dir.name}-best-link"
    link.symlink_to(run_dir / "best", target_is_directory=True)
    (run_dir / "best" / "sub").mkdir()
    for out in (run_dir / "best", run_dir / "best" / ".", link, run_dir / "best" / "sub", run_dir / "tb"):
        with pytest.raises(UsageError, match=r"is in the (best|tb) of the run in .*, which that run's"):
            with RunFolder(out, overwrite=True):
                pytest.fail("never entered")
    (run_dir / "best" / "sub").rmdir()
    assert checksum(run_dir) == before


def test_an_overwrite_takes_the_eval_outputs_of_the_old_run_too(run_dir):
    """robustness.csv and the response figures are about the old run: they go with it."""
    for name in ("robustness.csv", "responses.png", "barycenters.png"):
        (run_dir / name).write_text("about the old run")
    with RunFolder(run_dir, overwrite=True):
        (run_dir / "config.json").write_text("the new run's")
    assert sorted(os.listdir(run_dir)) == ["config.json"]


def test_eval_outputs_go_to_the_run_or_a_folder_of_no_other_run(run_dir, tmp_path):
    from agents.run_folder import derived_output

    assert derived_output(run_dir, None) == run_dir
    assert derived_output(run_dir, tmp_path / "figures") == tmp_path / "figures"
    other = tmp_path / "other"
    other.mkdir()
    (other / "config.json").write_text("{}")
    with pytest.raises(UsageError, match="is the folder of another run"):
        derived_output(run_dir, other)
    (other / "best").mkdir()
    for inside in (other / "best", run_dir / "tb"):
        with pytest.raises(UsageError, match=r"is in the (best|tb) of the run in"):
            derived_output(run_dir, inside)


def test_a_failing_new_run_removes_the_folders_it_made(tmp_path):
    with pytest.raises(RuntimeError), RunFolder(tmp_path / "a" / "b" / "c"):
        (tmp_path / "a" / "b" / "c" / "config.json").write_text("the new run's")
        raise RuntimeError("the first update failed")
    assert not (tmp_path / "a").exists()


def test_a_config_count_edited_by_hand_is_refused_by_name():
    from agents.config import RunConfig, make_run_config

    data = make_run_config().to_dict()
    with pytest.raises(ValueError, match=r"total_frames must be an integer in 1\.\.10,000,000,000, got inf"):
        RunConfig.from_dict({**data, "total_frames": float("inf")})
    with pytest.raises(ValueError, match="num_envs must be an integer in 1..1,000,000, got True"):
        RunConfig.from_dict({**data, "num_envs": True})
