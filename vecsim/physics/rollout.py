"""Running actuation slots on a batch of spacecraft and recording what the gyro would sample.

``run_slot`` holds one normalised action for a whole slot; ``run_sequence`` runs slots in order.
Samples are taken every ``sample_every`` integration steps (the gyro rate), at the end of a step;
sample 0 of a sequence is the initial state.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
import torch

from vecsim.inputs.limits import SAMPLING_RTOL
from vecsim.inputs.manifest import Manifest, steps_in
from vecsim.physics.dynamics import Plant, State, body_rates, step, wheel_speed


class Samples(NamedTuple):
    """Sampled true quantities, time on axis -2: omega (*S, T, 3) rad/s, quaternion (*S, T, 4),
    wheel_speed (*S, T, M) rad/s relative to the body, wheel_current (*S, T, M) A."""

    omega: torch.Tensor
    quaternion: torch.Tensor
    wheel_speed: torch.Tensor
    wheel_current: torch.Tensor


class Usage(NamedTuple):
    """Actuator usage over a slot or a sequence: thruster_on_time (*S, N) s at full output
    (the propellant measure: integral of valve opening times output scale); wheel_energy (*S, M) J
    of electrical energy, the integral of V i (negative while a wheel regenerates)."""

    thruster_on_time: torch.Tensor
    wheel_energy: torch.Tensor


def sample(plant: Plant, state: State) -> Samples:
    """The sampled quantities of ``state``, with a time axis of length 1."""
    values = (
        body_rates(plant, state),
        state.quaternion,
        wheel_speed(plant, state),
        state.wheel_current,
    )
    return Samples(*(v.unsqueeze(-2) for v in values))


def gyro_period_steps(manifest: Manifest, dt: float | None = None) -> int:
    """Integration steps between gyro samples."""
    dt = manifest.simulation.dt if dt is None else dt
    n = steps_in(1.0 / manifest.gyro.rate_hz, dt)
    if n is None:
        raise ValueError(f"gyro period {1.0 / manifest.gyro.rate_hz} s is not a whole number of {dt} s steps")
    return n


def check_gyro_times(t, period: float) -> None:
    """Refuse (ValueError) telemetry times t (T,) s other than sample k at k ``period`` s (the
    gyro's), each within ``SAMPLING_RTOL`` of a step (float32 timestamps, clock jitter; no drift)."""
    t = np.asarray(t, dtype=np.float64)
    off = np.abs(t - period * np.arange(len(t)))
    if not (off <= SAMPLING_RTOL * period).all():  # NaN is off too
        k = int(np.argmin(off <= SAMPLING_RTOL * period))
        raise ValueError(
            f"telemetry must start at t = 0 and be sampled every {period:g} s (the manifest's gyro), "
            f"within {SAMPLING_RTOL:g} of a step; sample {k} is at {t[k]:.9g} s"
        )


def step_and_sample(
    plant: Plant, state: State, action: torch.Tensor, t_slot
) -> tuple[State, object, Samples]:
    """One ``vecsim.physics.dynamics.step`` and the sampled quantities of its new state."""
    state, used = step(plant, state, action, t_slot)
    return state, used, sample(plant, state)


_fused = None
# Set by a Ctrl-C handler (agents.interrupt): a KeyboardInterrupt raised inside the compiled step's
# guards is dropped by torch, so the fused loop raises it again after the call.
STOP = threading.Event()


def fused_step_and_sample():
    """``step_and_sample`` compiled by ``torch.compile`` (inductor: the few hundred small tensor
    operations of a step become a few fused loops), for any batch size. The first call in a
    process compiles it (tens of seconds on a small CPU; a few once inductor's on-disk cache
    holds it)."""
    global _fused
    if _fused is None:
        _fused = torch.compile(step_and_sample, dynamic=True)
    return _fused


def run_slot(
    plant: Plant, state: State, action: torch.Tensor, n_steps: int, sample_every: int, fused: bool = False
) -> tuple[State, Samples, Usage]:
    """Hold ``action`` (*S, A) (or (A,), shared) for ``n_steps`` steps from the start of a slot.

    Returns the final state, the samples taken after every ``sample_every``-th step
    (``n_steps // sample_every`` of them) and the slot's actuator usage. ``fused`` runs the
    compiled step (``fused_step_and_sample``): the same equations, to round-off.
    """
    action = action.to(dtype=plant.inertia.dtype, device=plant.inertia.device)
    action = action.expand(plant.batch_shape + (plant.action_size,))
    on_time = torch.zeros_like(state.valve)
    energy = torch.zeros_like(state.wheel_current)
    taken = []
    like = dict(dtype=plant.inertia.dtype, device=plant.inertia.device)
    for k in range(n_steps):
        if fused:  # t_slot as a tensor: one compiled graph for every k
            state, used, now = fused_step_and_sample()(
                plant, state, action, torch.tensor(k * plant.dt, **like)
            )
            if STOP.is_set():
                raise KeyboardInterrupt
        else:
            state, used = step(plant, state, action, k * plant.dt)
        on_time = on_time + used.thruster_opening * plant.dt
        energy = energy + used.wheel_power * plant.dt
        if (k + 1) % sample_every == 0:
            taken.append(now if fused else sample(plant, state))
    samples = Samples(*(torch.cat(parts, dim=-2) for parts in zip(*taken))) if taken else None
    return state, samples, Usage(on_time, energy)


def run_sequence(
    plant: Plant,
    state: State,
    actions: torch.Tensor,
    durations,
    sample_every: int,
) -> tuple[State, torch.Tensor, Samples, Usage]:
    """Run slots in order: ``actions`` (n_slots, A) shared by the batch, or (*S, n_slots, A).

    ``durations`` (n_slots,) s, each a whole number of steps. Returns the final state, the sample
    times t (T,) s, the samples (time on axis -2, sample 0 the initial state) and the total usage.
    """
    durations = [float(d) for d in durations]
    taken, times = [sample(plant, state)], [0.0]
    on_time = torch.zeros_like(state.valve)
    energy = torch.zeros_like(state.wheel_current)
    elapsed_steps = 0
    for index, duration in enumerate(durations):
        n_steps = steps_in(duration, plant.dt)
        if n_steps is None:
            raise ValueError(
                f"slot {index}: duration {duration} s is not a whole number of {plant.dt} s steps"
            )
        state, samples, usage = run_slot(plant, state, actions[..., index, :], n_steps, sample_every)
        if samples is not None:
            taken.append(samples)
            first = elapsed_steps + sample_every
            times.extend(plant.dt * k for k in range(first, elapsed_steps + n_steps + 1, sample_every))
        elapsed_steps += n_steps
        on_time, energy = on_time + usage.thruster_on_time, energy + usage.wheel_energy
    samples = Samples(*(torch.cat(parts, dim=-2) for parts in zip(*taken)))
    t = torch.tensor(times, dtype=plant.inertia.dtype)
    return state, t, samples, Usage(on_time, energy)
