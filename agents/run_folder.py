"""A run's folder: written without losing the run it replaces, read with a check that its parts
belong together.

**Writing** (``RunFolder``, used by ``agents.train``, ``agents.design`` and ``eval.excite``).
A folder that already holds files is written only with ``--resume`` (a training continues it) or
``--overwrite``. An overwrite keeps the old run until the new one stands: every file or folder a
run writes (``RUN_FILES``) is moved aside into ``OUT/.old-run`` before the new run starts, and is
deleted only once the new run stands (a training: its first checkpoint; the other commands: all
their files written). On any failure or Ctrl-C before that, the new files are removed and the old
ones put back. Each step is a rename inside the folder, and the aside folder's name says which
step was under way, so that a kill at any point is undone the next time a command opens the
folder (``recover``):

    .old-run.moving      the old files were being moved aside: move them back
    .old-run             the new run never stood: remove its files, move the old ones back
    .old-run.restoring   the new run's files are removed: move the old ones back
    .old-run.discarding  the new run stands: delete the old one

Each of these folders holds the file ``.made-by-overwrite``: one without it is not taken for
ours (a user's folder of that name is refused by path, never emptied or deleted). A symbolic link
among the run's files is moved and removed as a link (what it points to is never touched); what
cannot be moved is refused by its path before anything is moved. A run that fails or is stopped
before it stands leaves nothing of its own: its files are removed (a folder the command created,
too), so that the same command can be given again. ``--resume`` refuses a run whose files include
a symbolic link, since a resumed run rewrites its files in place, and a link would carry that
into another folder.

**Reading** (``load_run``): ``config.json`` (the run's manifest and scenario), ``best_sequence.json``
and ``classifier.pt``, checked to belong together: the classifier was calibrated for this sequence,
on the content of the manifest and scenario that config.json names (their digests, not only their
names), for the candidate configurations they give. Every problem is a ``RunError`` naming the
folder and the file.
"""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from agents.config import RunConfig
from agents.metrics import read_metrics
from vecsim.identification.classifier import BarycenterClassifier, ClassifierError
from vecsim.inputs.cli import UsageError, writable_dir
from vecsim.inputs.files import read_json
from vecsim.inputs.manifest import Manifest, ManifestError, config_reference, load_manifest
from vecsim.inputs.scenario import Scenario, ScenarioError, candidate_stages, load_scenario
from vecsim.inputs.sequence import Sequence, SequenceError, load_sequence, sequence_to_json

DERIVED_FILES = (  # what the eval commands write into a run's folder about it (eval.plots, eval.robustness)
    "responses.png", "barycenters.png", "robustness.csv", "robustness_sensor.png", "robustness_actuation.png",
)  # fmt: skip
RUN_FILES = (  # everything a command writes into a run folder (training, design, excitation, eval)
    "config.json", "metrics.csv", "metrics.tmp", "tb", "checkpoint.pt", "checkpoint.tmp", "best",
    "best_sequence.json", "classifier.pt", "reward.png", "actuators.png", "summary.json",
    "design.csv", "objective.png", *DERIVED_FILES,
)  # fmt: skip
ASIDE = ".old-run"
MOVING, RESTORING, DISCARDING = f"{ASIDE}.moving", f"{ASIDE}.restoring", f"{ASIDE}.discarding"
STEPS = (MOVING, ASIDE, RESTORING, DISCARDING)
MARK = ".made-by-overwrite"  # inside every step folder: it is ours


class RunError(ValueError):
    """A run folder that cannot be used; the message names the folder and the file."""


# ------------------------------------------------------------------------------------ writing
def run_owning(path: Path) -> tuple[Path, str] | None:
    """The run folder that ``path`` lies in a file or folder of (a run file's name beside a
    config.json: its ``best/``, ``tb/``, ``checkpoint.pt``, ...), with that file's name, else None.
    Links and ``.`` are resolved first: what counts is where the command would write. Those files
    are their run's command's to write, and nothing else's."""
    resolved = Path(path).resolve()
    for part in (resolved, *resolved.parents):
        if part.name in RUN_FILES and (part.parent / "config.json").is_file():
            return part.parent, part.name
    return None


def refuse_part_of_run(path: Path, flag: str) -> None:
    """Refuse (UsageError) a folder to write that lies in a run's own files (``run_owning``)."""
    owner = run_owning(path)
    if owner is not None:
        raise UsageError(
            f"{flag} {path} is in the {owner[1]} of the run in {owner[0]}, which that run's command writes; "
            f"give another {flag}"
        )


def derived_output(run: Path, out: Path | None, flag: str = "--out") -> Path:
    """The folder where an eval command writes what it finds about ``run``: ``out``, by default
    the run's own. Another run's folder, or a folder of a run's own files (``best/``, ``tb/``), is
    refused (UsageError): what is written there would be taken for that run's."""
    if out is None or Path(out).resolve() == Path(run).resolve():
        return writable_dir(Path(run), flag)
    refuse_part_of_run(out, flag)
    if (Path(out) / "config.json").is_file():
        raise UsageError(
            f"{flag} {out} is the folder of another run (it holds config.json): what is found about {run} "
            f"would be taken for that run's; give another {flag}"
        )
    return writable_dir(Path(out), flag)


def _entries(folder: Path, names=RUN_FILES) -> list[str]:
    """Those of ``names`` present in ``folder`` (a dangling link counts)."""
    return [name for name in names if os.path.lexists(folder / name)]


def _real_dir(path: Path) -> bool:
    return path.is_dir() and not path.is_symlink()


def _remove(path: Path) -> None:
    """Delete a file, a link (not what it points to) or a folder tree."""
    if _real_dir(path):
        shutil.rmtree(path)
    else:
        path.unlink()


def _held(step: Path) -> list[str]:
    """The run files in a step folder (its mark aside)."""
    return sorted(set(os.listdir(step)) - {MARK})


def _drop(step: Path) -> None:
    """Remove an emptied step folder and its mark."""
    (step / MARK).unlink(missing_ok=True)
    step.rmdir()


def _move_all(source: Path, target: Path, names: list[str]) -> None:
    """Rename each of ``names`` from ``source`` into ``target``; never over an existing entry."""
    for name in names:
        if os.path.lexists(target / name):
            raise UsageError(
                f"{target / name} and {source / name} both exist: move one away by hand (nothing was deleted)"
            )
        os.rename(source / name, target / name)


def _refuse_links(out: Path) -> None:
    """Refuse (UsageError) to resume a run whose files, or best/'s, include a symbolic link."""
    names = [out / name for name in _entries(out)]
    if _real_dir(out / "best"):
        names += sorted((out / "best").iterdir())
    for path in names:
        if path.is_symlink():
            raise UsageError(
                f"--resume: {path} is a symbolic link (to {os.readlink(path)}): a resumed run rewrites its "
                "files in place, which would write into another folder; replace the link with a copy"
            )


def _check_removable(out: Path, names: list[str]) -> None:
    """Refuse (UsageError, by path) what an overwrite could not move aside and later delete."""
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--overwrite: cannot replace the files of {out} (no write permission on it)")
    for name in names:
        path = out / name
        if not _real_dir(path):
            continue  # a file or a link: renaming and unlinking need only the folder's permission
        for folder, _, _ in os.walk(path):
            if not os.access(folder, os.W_OK | os.X_OK):
                raise UsageError(f"--overwrite: cannot remove {folder} (not writable): nothing changed")


def recover(out: Path) -> str | None:
    """Finish or undo what an overwrite killed halfway left in ``out`` (module docstring); a
    note for the user when an earlier run was put back, else None."""
    for step in STEPS:
        path = out / step
        if _real_dir(path) and not os.listdir(path):
            path.rmdir()  # made by a command killed before it marked it: nothing was moved yet
        elif os.path.lexists(path) and not (_real_dir(path) and (path / MARK).is_file()):
            raise UsageError(
                f"{path} is not a folder this tool made (it lacks {MARK}): move it away, then run again"
            )
    if (out / DISCARDING).exists():
        shutil.rmtree(out / DISCARDING)
    restored = False
    if (out / MOVING).exists():  # the old files are split between out and the aside folder
        _move_all(out / MOVING, out, _held(out / MOVING))
        _drop(out / MOVING)
        restored = True
    if (out / ASIDE).exists():  # every run file in out is the new run's, which never stood
        for name in _entries(out):
            _remove(out / name)
        os.rename(out / ASIDE, out / RESTORING)
    if (out / RESTORING).exists():
        _move_all(out / RESTORING, out, _held(out / RESTORING))
        _drop(out / RESTORING)
        restored = True
    if restored:
        return f"note: {out}: put back the run that an interrupted --overwrite had moved aside"
    return None


class RunFolder:
    """The output folder of a command that writes a run (module docstring), as a context:

        with RunFolder(out, overwrite=args.overwrite) as folder:
            ...write the run's files...
            folder.stand()   # optional: the new run stands from here on (a training's first checkpoint)

    Leaving the block normally makes the new run stand; an exception removes its files and puts
    the old run back (``restored`` then says so), and propagates. ``resume``: the folder's run is
    continued, nothing is moved. ``note``: what ``recover`` said on opening, or None."""

    def __init__(
        self, out: Path, *, overwrite: bool = False, resume: bool = False, resumable: bool = False,
        flag: str = "--out",
    ):  # fmt: skip
        """``resumable``: the command takes ``--resume`` (a training), which a refusal then offers."""
        self.out, self.overwrite, self.resume, self.flag = Path(out), overwrite, resume, flag
        self.resumable = resumable
        self.aside = False  # the old run's files lie in OUT/.old-run
        self.stood = False  # the new run stands (``stand``): a failure from here on keeps it
        self.created = None  # the outermost folder this command created (None: OUT existed)
        self.restored = False
        self.note = None

    def check(self) -> None:
        """Refuse (UsageError) a folder that holds files without --resume or --overwrite, after
        undoing what an overwrite killed halfway left there; a command with long work before it
        writes calls this first, so that the refusal comes before the work."""
        out = self.out
        refuse_part_of_run(out, self.flag)
        if out.is_dir() and self.note is None:
            self.note = recover(out)
            if self.note:
                print(self.note, file=sys.stderr)
        held = sorted(os.listdir(out)) if out.is_dir() else []
        if self.resume:
            _refuse_links(out)
        if held and not (self.resume or self.overwrite):
            more = ", ..." if len(held) > 4 else ""
            resume = "--resume to continue that run, " if self._resumable() else ""
            raise UsageError(
                f"{self.flag} {out} already holds {', '.join(held[:4])}{more}: give {resume}--overwrite "
                f"to replace it, or another {self.flag}"
            )

    def __enter__(self) -> RunFolder:
        out = self.out
        self.check()
        missing = [folder for folder in (out, *out.parents) if not os.path.lexists(folder)]
        self.created = missing[-1] if missing else None
        writable_dir(out, self.flag)
        old = _entries(out) if self.overwrite else []
        if old:
            _check_removable(out, old)
            (out / MOVING).mkdir()
            (out / MOVING / MARK).write_text("the run that --overwrite replaces, until the new one stands\n")
            try:
                _move_all(out, out / MOVING, old)
            except OSError as err:
                _move_all(out / MOVING, out, _held(out / MOVING))
                _drop(out / MOVING)
                raise UsageError(
                    f"--overwrite: cannot move {err.filename} aside ({err.strerror}); nothing was changed"
                ) from None
            os.rename(out / MOVING, out / ASIDE)
            self.aside = True
        return self

    def _resumable(self) -> bool:
        return self.resumable and (self.out / "checkpoint.pt").is_file()

    def stand(self) -> None:
        """The new run stands: delete the old one (a failure to delete is reported, not raised)."""
        self.stood = True
        if not self.aside:
            return
        os.rename(self.out / ASIDE, self.out / DISCARDING)
        self.aside = False
        try:
            shutil.rmtree(self.out / DISCARDING)
        except OSError as err:
            print(
                f"warning: the replaced run's files are left in {self.out / DISCARDING} ({err.strerror}); "
                "delete them by hand",
                file=sys.stderr,
            )

    def __exit__(self, kind, error, traceback) -> bool:
        out = self.out
        if kind is None:
            self.stand()
        elif not (self.stood or self.resume):  # the new run never stood: nothing of it stays
            for name in _entries(out):
                _remove(out / name)
            if self.aside:  # and the old one comes back
                os.rename(out / ASIDE, out / RESTORING)
                _move_all(out / RESTORING, out, _held(out / RESTORING))
                _drop(out / RESTORING)
                self.aside, self.restored = False, True
            elif self.created is not None:  # and the folders it made, while nothing else is in them
                for folder in (out, *out.parents):
                    if not (_real_dir(folder) and not os.listdir(folder)):
                        break
                    folder.rmdir()
                    if folder == self.created:
                        break
        return False


# ------------------------------------------------------------------------------------ reading
@dataclass(frozen=True)
class TrainedRun:
    folder: Path
    config: RunConfig
    manifest: Manifest
    scenario: Scenario
    sequence: Sequence
    classifier: BarycenterClassifier | None  # None when the caller did not need classifier.pt


def load_run(folder: Path, need=("config.json", "classifier.pt", "best_sequence.json")) -> TrainedRun:
    """The run in ``folder`` (module docstring); ``need`` lists the files the caller cannot do without."""
    folder = Path(folder)
    missing = [name for name in need if not (folder / name).is_file()]
    if missing:
        aside = next((folder / s for s in (MOVING, ASIDE, RESTORING) if os.path.lexists(folder / s)), None)
        hint = (
            f" ({aside} holds the run that an interrupted --overwrite moved aside: the next command that "
            "writes this folder puts it back)"
            if aside
            else ""
        )
        raise RunError(f"{folder} lacks {missing}: not the folder of a finished training run{hint}")
    try:
        config = RunConfig.from_dict(read_json(folder / "config.json", "run configuration", RunError))
    except (TypeError, ValueError) as err:
        raise RunError(f"{folder / 'config.json'}: not a run configuration of this tool ({err})") from None
    if not isinstance(config.manifest, str) or not isinstance(config.scenario, str):
        raise RunError(f"{folder / 'config.json'}: manifest and scenario must be file names")
    try:
        manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
        sequence = load_sequence(folder / "best_sequence.json", manifest)
        classifier = BarycenterClassifier.load(folder / "classifier.pt") if "classifier.pt" in need else None
        expected = [manifest.configuration(s).name for s in candidate_stages(scenario, manifest)]
    except (ManifestError, ScenarioError, SequenceError, ClassifierError) as err:
        raise RunError(f"{folder}: {err}") from None
    for kind, loaded, recorded in (("manifest", manifest, config.manifest_digest),
                                   ("scenario", scenario, config.scenario_digest)):  # fmt: skip
        if recorded and recorded != loaded.digest:
            raise RunError(
                f"{folder / 'config.json'} records a {kind} of content digest {recorded}, but "
                f"{loaded.source} now has {loaded.digest}: it was edited since the run was made, or "
                "config.json is another run's; not the files of one run"
            )
    if classifier is not None:
        _check_classifier(folder, classifier, manifest, scenario, sequence, expected)
    _check_metrics(folder, config)
    return TrainedRun(folder, config, manifest, scenario, sequence, classifier)


def _check_metrics(folder: Path, config: RunConfig) -> None:
    """metrics.csv, where there is one, is this run's: a row for each update 1, 2, ... at the
    frames that config.json's rollout gives (another run's metrics, or lost rows, are refused)."""
    try:
        rows = read_metrics(folder / "metrics.csv")
    except ValueError as err:
        raise RunError(str(err)) from None
    for k, row in enumerate(rows, start=1):
        if row["update"] != k or row["frames"] != k * config.frames_per_update:
            raise RunError(
                f"{folder / 'metrics.csv'}: row {k} is update {row['update']} at {row['frames']} frames, but "
                f"config.json's run collects {config.frames_per_update} frames an update: not the files of "
                "one run"
            )


def _check_classifier(folder, classifier, manifest, scenario, sequence, expected) -> None:
    """The classifier was made for this run's sequence, manifest, scenario and configurations."""
    if classifier.sequence and classifier.sequence != sequence_to_json(sequence, manifest):
        raise RunError(
            f"{folder / 'best_sequence.json'} is not the sequence that {folder / 'classifier.pt'} was "
            "calibrated for: not the files of one run"
        )
    if classifier.sequence and abs(classifier.duration - float(sum(sequence.durations))) > 1e-9:
        raise RunError(
            f"{folder / 'classifier.pt'} reads {classifier.duration:g} s of response, but its sequence lasts "
            f"{float(sum(sequence.durations)):g} s: not the files of one run"
        )
    made = classifier.calibration
    named = config_reference(scenario.source, "scenario")
    if made.get("scenario") is not None and config_reference(made["scenario"], "scenario") != named:
        raise RunError(
            f"{folder / 'classifier.pt'} was calibrated with the scenario {made['scenario']}, but "
            f"config.json names {scenario.source}: not the files of one run"
        )
    for kind, loaded in (("manifest", manifest), ("scenario", scenario)):
        digest = made.get(f"{kind}_digest")  # classifiers made before digests were recorded have none
        if digest is not None and digest != loaded.digest:
            raise RunError(
                f"{folder / 'classifier.pt'} was calibrated on a {kind} of other content (digest {digest}) "
                f"than config.json's {loaded.source} ({loaded.digest}): not the files of one run"
            )
    if classifier.configurations != expected:
        raise RunError(
            f"{folder / 'classifier.pt'} identifies {classifier.configurations}, but config.json's manifest "
            f"{manifest.source} and scenario give the configurations {expected}: not the files of one run"
        )
