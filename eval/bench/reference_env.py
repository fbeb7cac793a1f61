"""The paper-style reference environment, for comparisons only: numpy and tslearn, one at a time.

``ReferenceDeployerEnv`` is ``vecsim.envs.gym.DeployerGymEnv`` (same episode, reward, noise and
random streams) with the two expensive parts done as the paper did them:

* ``NumpySimulator``: each spacecraft integrated on its own by the numpy loop of
  ``eval.bench.numpy_sim`` (the same model and discretisation as ``vecsim``);
* ``TslearnClusterer``: ``tslearn.clustering.TimeSeriesKMeans(metric="softdtw")`` at every step,
  one environment after another.

Given the same seed and actions it reproduces ``DeployerGymEnv``'s responses to 1e-9 of the
largest rate (tested; round-off of a different summation order) and its F1 exactly.
"""

from __future__ import annotations

import numpy as np
import torch
from tslearn.clustering import EmptyClusterError, TimeSeriesKMeans

from eval.bench.numpy_sim import NumpySpacecraft
from vecsim.envs.gym import DeployerGymEnv
from vecsim.inputs.manifest import Manifest, load_manifest
from vecsim.inputs.scenario import Classifier, load_scenario
from vecsim.physics.dynamics import Plant

ERRORS = ("thruster_scale", "wheel_voltage_scale", "dipole_scale", "disturbance_torque")


class NumpySimulator:
    """Every spacecraft of the core's batch (E, C, R) as its own ``NumpySpacecraft``."""

    def __init__(self, manifest: Manifest):
        self.manifest = manifest
        self.crafts: dict[int, list] = {}

    def reset(self, plant: Plant, envs: list[int]) -> None:
        r = plant.realisation
        for e in envs:
            rows = []
            for c in range(plant.batch_shape[1]):
                row = []
                for k in range(plant.batch_shape[2]):
                    craft = NumpySpacecraft(
                        self.manifest, plant.inertia[e, c, k].cpu().numpy(),
                        *(getattr(r, name)[e, c, k].cpu().numpy()
                          for name in ERRORS),
                    )  # fmt: skip
                    craft.reset(r.omega0[e, c, k].cpu().numpy())
                    row.append(craft)
                rows.append(row)
            self.crafts[e] = rows

    def run_slot(self, plant, state, action: torch.Tensor, n_steps: int, sample_every: int):
        """As ``vecsim.episodes.core.BatchedSimulator.run_slot``; the torch state is passed through unused."""
        omega, on_time, energy = [], [], []
        for e in range(action.shape[0]):
            act = action[e].cpu().numpy()
            runs = [[craft.run_slot(act, n_steps, sample_every) for craft in row] for row in self.crafts[e]]
            omega.append([[run[0] for run in row] for row in runs])
            on_time.append([[run[1] for run in row] for row in runs])
            energy.append([[run[2] for run in row] for row in runs])
        return (state, *(torch.as_tensor(np.array(v)) for v in (omega, on_time, energy)))


class TslearnClusterer:
    """tslearn's soft-DTW k-means on each environment's problem in turn, with the scenario's
    classifier settings. Where tslearn's final assignment leaves a cluster empty it raises
    ``EmptyClusterError`` after setting the labels; those labels are scored, as ours are."""

    def __init__(self, settings: Classifier):
        self.settings = settings

    def reset(self, envs: list[int]) -> None:
        pass

    def labels(
        self, series: torch.Tensor, envs: list[int], n_clusters: int, random_states: list
    ) -> np.ndarray:
        s, out = self.settings, []
        for x, rs in zip(series.numpy(), random_states):
            kmeans = TimeSeriesKMeans(
                n_clusters=n_clusters, metric="softdtw", metric_params={"gamma": s.gamma},
                max_iter=s.max_iter, n_init=s.n_init, max_iter_barycenter=s.max_iter_barycenter,
                random_state=rs,
            )  # fmt: skip
            try:
                kmeans.fit(x)
            except EmptyClusterError:
                pass
            out.append(kmeans.labels_)
        return np.stack(out)


class ReferenceDeployerEnv(DeployerGymEnv):
    """``DeployerGymEnv`` with the numpy simulator and tslearn's k-means (module docstring)."""

    def __init__(self, manifest="deployer", scenario="speed", seed: int = 0):
        manifest, scenario = load_manifest(manifest), load_scenario(scenario)
        super().__init__(
            manifest, scenario, seed, simulator=NumpySimulator(manifest),
            clusterer=TslearnClusterer(scenario.classifier),
        )  # fmt: skip
