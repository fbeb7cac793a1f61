"""The paper-style reference environment, for comparisons only: numpy and tslearn, one at a time.

Same episode, reward and noise as ``vecsim.gym_env.DeployerGymEnv`` (it reuses the core's episode
logic and its random streams), but the two expensive parts are done as the paper did them:

* simulation: each spacecraft integrated on its own by the numpy loop of ``eval.numpy_sim`` (the
  same model and discretisation as ``vecsim``);
* clustering: ``tslearn.clustering.TimeSeriesKMeans(metric="softdtw")`` at every step.

Given the same seed and actions it reproduces ``DeployerGymEnv``'s responses to round-off (1e-9)
and its F1, so every comparison between the two is like for like.
"""

from __future__ import annotations

import numpy as np
import torch
from tslearn.clustering import TimeSeriesKMeans

from eval.numpy_sim import NumpySpacecraft
from vecsim.core import DeployerCore
from vecsim.gym_env import DeployerGymEnv


class ReferenceCore(DeployerCore):
    """``DeployerCore`` with numpy per-spacecraft simulation and tslearn clustering."""

    def reset(self, mask=None):
        obs = super().reset(mask)
        mask = (
            torch.ones(self.num_envs, dtype=torch.bool) if mask is None else torch.as_tensor(mask).reshape(-1)
        )
        if not hasattr(self, "crafts"):
            self.crafts = [
                [[None] * self.n_real for _ in range(self.n_configs)] for _ in range(self.num_envs)
            ]
        r = self.realisation
        for e in torch.nonzero(mask).reshape(-1).tolist():
            for c, config in enumerate(self.configurations):
                for k in range(self.n_real):
                    craft = NumpySpacecraft(
                        self.manifest,
                        config.massprops.inertia,
                        r.thruster_scale[e, c, k].cpu().numpy(),
                        r.wheel_voltage_scale[e, c, k].cpu().numpy(),
                        r.dipole_scale[e, c, k].cpu().numpy(),
                        r.disturbance_torque[e, c, k].cpu().numpy(),
                    )
                    craft.reset(r.omega0[e, c, k].cpu().numpy())
                    self.crafts[e][c][k] = craft
        return obs

    def _simulate_slot(self, action: torch.Tensor):
        omega, on_time, energy = [], [], []
        for e in range(self.num_envs):
            act = action[e].cpu().numpy()
            runs = [
                [craft.run_slot(act, self.slot_steps, self.gyro_every) for craft in row]
                for row in self.crafts[e]
            ]
            omega.append([[run[0] for run in row] for row in runs])
            on_time.append([[run[1] for run in row] for row in runs])
            energy.append([[run[2] for run in row] for row in runs])
        return tuple(torch.as_tensor(np.array(v)) for v in (omega, on_time, energy))

    def _classify(self) -> np.ndarray:
        clf = self.scenario.classifier
        f1 = np.zeros(self.num_envs)
        for e, series in enumerate(self.series()):
            kmeans = TimeSeriesKMeans(
                n_clusters=self.n_configs,
                metric="softdtw",
                metric_params={"gamma": clf.gamma},
                max_iter=clf.max_iter,
                n_init=clf.n_init,
                max_iter_barycenter=clf.max_iter_barycenter,
                random_state=self._kmeans_streams[e],
            ).fit(series.numpy())
            f1[e] = self._score(kmeans.labels_[None])[0]
        return f1


class ReferenceDeployerEnv(DeployerGymEnv):
    """``DeployerGymEnv`` on the reference core (module docstring)."""

    core_class = ReferenceCore
