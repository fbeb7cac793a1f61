"""Actuation sequences: a list of constant-command slots, read from and written to JSON.

A sequence file is a JSON list; each slot is an object with (all optional)

    duration       s, a whole number of simulation steps (default: the manifest's slot_duration);
                   all slots together at most an episode (max_slots x slot_duration)
    thrusters      N duties in [0, 1]          (default: all 0)
    wheels         M voltages in [-1, 1], times the supply voltage (default: all 0)
    magnetorquers  3 dipoles in [-1, 1], times the maximum dipole (default: all 0)

normalised exactly as the environment's action space is (``vecsim.inputs.action``). A bad slot is a
``SequenceError`` naming the slot index and the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vecsim.inputs.action import ActionLayout
from vecsim.inputs.files import as_number, read_json
from vecsim.inputs.manifest import Manifest, steps_in


class SequenceError(ValueError):
    """A sequence that cannot be applied; the message names the slot and the field."""


@dataclass(frozen=True)
class Sequence:
    """actions (S, N + M + 3) normalised commands per slot; durations (S,) s."""

    actions: np.ndarray
    durations: np.ndarray

    def __len__(self) -> int:
        return len(self.durations)


def parse_sequence(data, manifest: Manifest, source: str = "<sequence>") -> Sequence:
    """Validate a decoded JSON sequence against ``manifest`` and return it as arrays."""
    if not isinstance(data, list) or not data:
        raise SequenceError(f"{source}: a sequence is a non-empty JSON list of slots, got {data!r}")
    groups = ActionLayout.of(manifest).groups()
    dt = manifest.simulation.dt
    actions, durations = [], []
    for index, slot in enumerate(data):
        where = f"{source}: slot {index}"
        if not isinstance(slot, dict):
            raise SequenceError(f"{where}: must be an object, got {slot!r}")
        unknown = sorted(set(slot) - set(groups) - {"duration"})
        if unknown:
            raise SequenceError(
                f"{where}: unknown field {unknown[0]!r} (fields: duration, {', '.join(groups)})"
            )
        given = slot.get("duration", manifest.simulation.slot_duration)
        duration = as_number(given)
        if duration is None or duration <= 0:
            raise SequenceError(f"{where}, field 'duration': must be a positive number, got {given!r}")
        if steps_in(duration, dt) is None:
            raise SequenceError(
                f"{where}, field 'duration': {duration} s is not a whole number of {dt} s steps"
            )
        row = []
        for name, (part, low, high) in groups.items():
            width = part.stop - part.start
            values = slot.get(name, [0.0] * width)
            if not isinstance(values, list) or len(values) != width:
                got = f"{len(values)} values" if isinstance(values, list) else repr(values)
                raise SequenceError(f"{where}, field {name!r}: expected {width} values, got {got}")
            for k, value in enumerate(values):
                if as_number(value) is None:
                    raise SequenceError(f"{where}, field {name!r}[{k}]: not a finite number: {value!r}")
                if not low <= value <= high:
                    raise SequenceError(
                        f"{where}, field {name!r}[{k}]: {value} is outside [{low:g}, {high:g}]"
                    )
            row.extend(float(v) for v in values)
        actions.append(row)
        durations.append(float(duration))
    horizon = manifest.simulation.max_slots * manifest.simulation.slot_duration
    if sum(durations) > horizon * (1 + 1e-12):
        raise SequenceError(
            f"{source}: the slots last {sum(durations):g} s in all, more than an episode of the manifest "
            f"(max_slots x slot_duration = {horizon:g} s)"
        )
    return Sequence(actions=np.array(actions), durations=np.array(durations))


def load_sequence(path: str | Path, manifest: Manifest) -> Sequence:
    """Read a sequence JSON file (see the module docstring)."""
    return parse_sequence(read_json(path, "sequence", SequenceError), manifest, source=str(path))


def sequence_to_json(sequence: Sequence, manifest: Manifest) -> list[dict]:
    """The JSON form of ``sequence`` (what ``load_sequence`` reads back)."""
    groups = ActionLayout.of(manifest).groups()
    slots = []
    for action, duration in zip(sequence.actions, sequence.durations):
        slot = {"duration": float(duration)}
        slot.update({name: [float(v) for v in action[part]] for name, (part, _, _) in groups.items()})
        slots.append(slot)
    return slots
