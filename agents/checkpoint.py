"""Checkpoints of a training run: written atomically, refused by name when they cannot be used.

``checkpoint.pt`` holds the update and frame counts, the run's configuration, the networks, the
optimiser, the best update so far (its number, evaluation return and networks), torch's random
state, and the running episodes (``agents.collectors.InFlight``: every environment's state and
random streams, and each collector worker's torch stream), which go on in the next rollout. It is
written to a temporary file, synced, and renamed over the old one, so a kill never leaves half a
checkpoint; it loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from agents.config import RunConfig

CHECKPOINT_FORMAT = 5  # 2: bounded log-std, per-update evaluation; 3: best update; 4: running episodes;
# 5: the best sequence itself


UNCOMPARED = {"total_frames", "manifest_digest", "scenario_digest"}


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: truncated, corrupted, or from another run's settings."""


def save_checkpoint(
    path: Path,
    update: int,
    frames: int,
    networks: dict,
    in_flight: dict | None,
    config: RunConfig,
    best: dict | None = None,
) -> None:
    """Write the checkpoint (module docstring). ``networks``: the state dicts of actor, critic and
    optimizer; ``in_flight``: the running episodes (``InFlight.read()``; None for the networks
    alone); ``best``: the best sequence so far (update, frames, eval_return, candidate, actions,
    networks)."""
    state = {
        "format": CHECKPOINT_FORMAT,
        "update": update,
        "frames": frames,
        "config": json.dumps(config.to_dict(), sort_keys=True),
        **networks,
        "best": best,
        "torch_rng": torch.get_rng_state(),
        # the policy samples on the GPU with --device cuda
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        "in_flight": in_flight,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: Path, config: RunConfig) -> dict:
    """Read a checkpoint; refuse (CheckpointError) a missing, truncated, corrupted or foreign one,
    one saved with other settings, or a ``total_frames`` below what it has trained."""
    if not path.exists():
        raise CheckpointError(f"{path}: no checkpoint to resume from")
    try:
        state = torch.load(path, weights_only=True)
    except Exception as err:  # torch raises several types for a damaged file; none is recoverable
        raise CheckpointError(
            f"{path}: unreadable or truncated checkpoint ({type(err).__name__}: {err})"
        ) from None
    if isinstance(state, dict) and "barycenters" in state:
        raise CheckpointError(f"{path}: a classifier (classifier.pt), not a checkpoint of the trainer")
    version = state.get("format") if isinstance(state, dict) else None
    if isinstance(version, int) and not isinstance(version, bool) and 1 <= version < CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: written by an earlier version of the trainer (format {state['format']}; this one "
            f"reads {CHECKPOINT_FORMAT}): start a new run, or resume it with that version"
        )
    if isinstance(version, bool) or version != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a checkpoint of this trainer (format {version!r})")
    try:
        saved = RunConfig.from_dict(json.loads(state["config"])).to_dict()
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: its configuration cannot be read ({err})") from None
    wanted = config.to_dict()
    # total_frames only says when to stop (the learning rate is constant), so a run may be extended;
    # the files' digests are compared below, where an old checkpoint without them is let through
    changed = sorted(k for k in wanted if k not in UNCOMPARED and saved.get(k) != wanted[k])
    if changed:
        differ = ", ".join(f"{k} {saved.get(k)!r}, now {wanted[k]!r}" for k in changed)
        raise CheckpointError(f"{path}: saved with other settings ({differ}); resume with the same flags")
    for kind in ("scenario", "manifest"):
        before, now = saved[f"{kind}_digest"], wanted[f"{kind}_digest"]
        if before and before != now:
            raise CheckpointError(
                f"{path}: the {kind} {wanted[kind]} has changed since the run started (content digest "
                f"{before}, now {now}): resuming would train on under other settings; restore the file, "
                "or start a new run (--overwrite, or another --out)"
            )
    counts = [state.get(key) for key in ("update", "frames")]
    if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts):
        raise CheckpointError(f"{path}: damaged checkpoint (update and frames {counts} are not counts)")
    if config.total_frames < state["frames"]:
        raise CheckpointError(
            f"{path}: --total-frames {config.total_frames} is below the {state['frames']} frames "
            "this checkpoint has trained; give at least that many"
        )
    return state


def restore_rng(state: dict) -> None:
    """Torch's random states (CPU, and CUDA where the run used it), from a checkpoint."""
    torch.set_rng_state(state["torch_rng"])
    if state.get("cuda_rng") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda_rng"])
