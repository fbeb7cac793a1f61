"""Standard excitations of classical system identification, as actuation sequences.

Each is a ``Sequence`` of ``slots`` slots of the manifest's slot duration, within the action bounds,
whose thrusters fire at most ``budget_s`` s at full output summed over all thrusters (the
propellant measure of ``thruster_on_time``; valve lag only lowers it). One command holds per slot,
so the excitations are built on the slot grid:

* ``prbs``: a pseudo-random binary sequence, each thruster, wheel and rod its own channel of a
  maximal-length 7-bit shift register (x^7 + x^6 + 1, period 127): a thruster fires or not, a wheel
  and a rod go to +1 or -1;
* ``3211``: the multi-step 3-2-1-1 about one body ``axis`` (+ for 3 slots, - for 2, + for 1, - for 1,
  then nothing; with fewer than 7 slots, its first ones: 5 slots are the 3-2 part): the thruster of
  most torque along +axis or -axis fires, and every wheel is driven so that its reaction on the
  body adds to it (by its spin axis's component along the axis, negated);
* ``chirp``: the wheels only (no propellant) on a swept cosine, from one cycle over the whole
  sequence to the slot grid's Nyquist rate, the M wheels 1/M of a cycle apart;
* ``pitch``: the hand-made sequence of ``eval.baselines``, the thruster of most torque about +y
  firing in every slot.

Where the budget is smaller than what the pattern would fire at full duty, every firing is
scaled down to the same duty, and where that pulse would be shorter than the thrusters' minimum
on-time, the latest firings are left out (``thruster_duties``). ``python -m eval.excite``
writes one as a folder that the evaluation commands read as they read a training run.
"""

from __future__ import annotations

import numpy as np

from vecsim.inputs.action import AXES, ActionLayout, thruster_about
from vecsim.inputs.manifest import Manifest
from vecsim.inputs.sequence import Sequence

KINDS = ("prbs", "3211", "chirp", "pitch")
MULTISTEP = (1, 1, 1, -1, -1, 1, -1)  # 3-2-1-1 in slots


def prbs_bits(count: int, channels: int, seed: int) -> np.ndarray:
    """Bits (count, channels) of a maximal-length 7-bit LFSR (x^7 + x^6 + 1), each channel the
    register started ``seed`` + 17 k steps further on."""
    state, stream = 0b1111111, []
    for _ in range(127):
        bit = ((state >> 6) ^ (state >> 5)) & 1
        state = ((state << 1) | bit) & 0x7F
        stream.append(bit)
    stream = np.array(stream)
    return np.stack([np.roll(stream, -(seed + 17 * k))[np.arange(count) % 127] for k in range(channels)], -1)


def thruster_duties(manifest: Manifest, fires: np.ndarray, budget_s: float) -> np.ndarray:
    """Duties (S, N) for the thruster-slots where ``fires`` (S, N) is True, all at one duty that
    spends at most ``budget_s`` (1 at most). Where that duty would make pulses shorter than the
    minimum on-time, the latest firings are dropped until the rest can fire at the shortest
    pulse; a budget below one such slot is refused."""
    duties = np.zeros(fires.shape)
    slot, thr = manifest.simulation.slot_duration, manifest.thrusters
    fires = fires.copy()
    if budget_s <= 0 or not fires.any():
        return duties
    shortest = thr.min_on_time * thr.pwm_frequency  # the duty of the shortest pulse
    if shortest * slot > budget_s:
        raise ValueError(
            f"--budget-s {budget_s:g} s is less than one slot of the shortest pulse "
            f"({shortest * slot:g} s at the minimum on-time {thr.min_on_time:g} s)"
        )
    while fires.sum() * shortest * slot > budget_s:
        fires[tuple(np.argwhere(fires)[-1])] = False
    duties[fires] = min(1.0, budget_s / (fires.sum() * slot))
    return duties


def excitation(
    kind: str, manifest: Manifest, slots: int, budget_s: float = 0.0, seed: int = 0, axis: str = "y"
) -> Sequence:
    """The excitation ``kind`` (``KINDS``) of ``slots`` slots within ``budget_s`` s of thruster
    on-time (module docstring)."""
    if kind not in KINDS:
        raise ValueError(f"excitation must be one of {', '.join(KINDS)}, got {kind!r}")
    if not 1 <= slots <= manifest.simulation.max_slots:
        raise ValueError(f"--slots must be in 1..{manifest.simulation.max_slots} (max_slots), got {slots}")
    if not budget_s >= 0 or not np.isfinite(budget_s):
        raise ValueError(f"--budget-s must be a finite number >= 0, got {budget_s!r}")
    if kind in ("3211", "pitch") and budget_s == 0:
        raise ValueError(f"{kind} fires thrusters: give it a thruster on-time budget (--budget-s)")
    if axis not in AXES:
        raise ValueError(f"--axis must be one of {', '.join(AXES)}, got {axis!r}")
    layout = ActionLayout.of(manifest)
    actions = np.zeros((slots, layout.size))
    thrusters, wheels, rods = (
        actions[:, layout.thrusters],
        actions[:, layout.wheels],
        actions[:, layout.magnetorquers],
    )
    if kind == "prbs":
        bits = prbs_bits(slots, layout.size, seed)
        thrusters[:] = thruster_duties(manifest, bits[:, layout.thrusters] > 0, budget_s)
        wheels[:] = 2.0 * bits[:, layout.wheels] - 1.0
        rods[:] = 2.0 * bits[:, layout.magnetorquers] - 1.0
    elif kind == "3211":
        signs = np.array([MULTISTEP[k] if k < len(MULTISTEP) else 0 for k in range(slots)], dtype=float)
        plus, minus = thruster_about(manifest, "+" + axis), thruster_about(manifest, "-" + axis)
        fires = np.zeros(thrusters.shape, dtype=bool)
        fires[signs > 0, plus], fires[signs < 0, minus] = True, True
        thrusters[:] = thruster_duties(manifest, fires, budget_s)
        share = np.asarray(manifest.wheels.axes)[:, AXES.index(axis)]
        wheels[:] = -signs[:, None] * share / max(np.abs(share).max(), 1e-12)  # the reaction is -g
    elif kind == "pitch":
        fires = np.zeros(thrusters.shape, dtype=bool)
        fires[:, thruster_about(manifest, "+y")] = True
        thrusters[:] = thruster_duties(manifest, fires, budget_s)
    else:  # chirp: phase of a linear sweep from 1 / slots to 1/2 cycle per slot, sampled per slot
        k = np.arange(slots)
        f0, f1 = 1.0 / slots, 0.5
        phase = 2 * np.pi * (f0 * k + (f1 - f0) * k**2 / (2 * max(slots - 1, 1)))
        m = np.arange(manifest.n_wheels)
        wheels[:] = np.cos(phase[:, None] + 2 * np.pi * m[None] / manifest.n_wheels)
    np.clip(actions, *(b.numpy() for b in layout.bounds()), out=actions)
    return Sequence(actions=actions, durations=np.full(slots, manifest.simulation.slot_duration))


def nominal_on_time(manifest: Manifest, sequence: Sequence) -> float:
    """Commanded thruster on-time (s at full output, all thrusters) of ``sequence``: duty times slot
    duration, where the pulse is at least the minimum on-time."""
    duties = sequence.actions[:, ActionLayout.of(manifest).thrusters]
    period = 1.0 / manifest.thrusters.pwm_frequency
    fired = np.where(duties * period < manifest.thrusters.min_on_time, 0.0, duties)
    return float((fired * sequence.durations[:, None]).sum())
