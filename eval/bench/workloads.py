"""Clustering workloads made by the simulator: the responses the environment's classifier sees.

``simulated_responses`` fires one actuation sequence at every candidate configuration of a
manifest, ``realisations`` noisy spacecraft each, for ``n_problems`` independent draws, and returns
the classifier's series (``vecsim.identification.classifier``: 1 s means of the gyro rates, relative to the
first, in mrad/s), with the true configuration of every series.
"""

from __future__ import annotations

import numpy as np
import torch

from vecsim.identification.preprocessing import classifier_series
from vecsim.inputs.action import ActionLayout, thruster_about
from vecsim.inputs.manifest import Manifest, load_manifest
from vecsim.inputs.scenario import Classifier
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.noise import draw_realisation, measure_rates
from vecsim.physics.rollout import gyro_period_steps, run_sequence

# one full-duty thruster slot about each of these, in turn: +pitch, +yaw, -pitch, +roll, -yaw, -roll
WORKLOAD_TORQUES = ("+y", "+z", "-y", "+x", "-z", "-x")


def workload_actions(manifest: Manifest, n_slots: int = 10) -> torch.Tensor:
    """(n_slots, A) normalised actions: one thruster at full duty per slot (``WORKLOAD_TORQUES``)."""
    actions = torch.zeros(n_slots, ActionLayout.of(manifest).size, dtype=torch.float64)
    for slot in range(n_slots):
        actions[slot, thruster_about(manifest, WORKLOAD_TORQUES[slot % len(WORKLOAD_TORQUES)])] = 1.0
    return actions


def simulated_responses(
    manifest: Manifest | str = "deployer",
    n_problems: int = 16,
    realisations: int = 10,
    n_slots: int = 10,
    sample_hz: float = 1.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Series X (P, C * R, T, 3) mrad/s and labels (P, C * R) of the configurations.

    T is the number of periods of ``sample_hz``, e.g. 50 for ten 5 s slots at 1 Hz.
    """
    manifest = load_manifest(manifest)
    configs = manifest.configurations
    shape = (n_problems, len(configs), realisations)
    generator = torch.Generator().manual_seed(seed)
    realisation = draw_realisation(manifest, shape, generator)
    plant = Plant.of_configurations(manifest, configs, realisation, shape, axis=1)
    durations = [manifest.simulation.slot_duration] * n_slots
    _, t, samples, _ = run_sequence(
        plant, initial_state(plant, realisation.omega0), workload_actions(manifest, n_slots), durations,
        gyro_period_steps(manifest),
    )  # fmt: skip
    rates = measure_rates(samples.omega, realisation.gyro_bias, manifest.gyro.noise_sigma, generator)
    every = round(manifest.gyro.rate_hz / sample_hz)
    series = classifier_series(rates, every, Classifier.rate_scale)
    labels = torch.arange(len(configs))[None, :, None].expand(shape)
    return series.reshape(n_problems, -1, *series.shape[-2:]).numpy(), labels.reshape(n_problems, -1).numpy()
