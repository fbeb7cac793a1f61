"""The environment's clusterers: what labels each environment's responses after a step.

``DeployerCore`` calls ``labels(series, envs, n_clusters, random_states)`` with the problems of the
environments ``envs`` that are at the same slot, and ``reset(envs)`` when episodes restart.

* ``KMeansClusterer`` (``mode = "exact"``): soft-DTW k-means from scratch at every step, with
  k-means++ seeding from each environment's random stream: tslearn's
  ``TimeSeriesKMeans(metric="softdtw")``, batched (``vecsim.softdtw.kmeans``). The validated reference.
* ``IncrementalClusterer`` (``mode = "incremental"``): each environment keeps its labels and
  centers between steps. A step extends the centers to the grown series (each center gains the
  mean of its members' new samples), assigns every series to its nearest center and stops when the
  labels are those of the last step; otherwise each center becomes the soft-DTW barycenter of its
  members (started from itself, tslearn's optimiser), and so on until the labels stop changing or
  ``max_iter``. The labels it returns are always the argmin of soft-DTW to the centers it keeps. It
  starts from scratch (the exact k-means, same random stream) after a reset, and wherever a warm
  start empties a cluster.
"""

from __future__ import annotations

import numpy as np
import torch

from vecsim.inputs.scenario import Classifier
from vecsim.softdtw.barycenter import softdtw_barycenter
from vecsim.softdtw.kmeans import SoftDTWKMeans
from vecsim.softdtw.metric import cdist_soft_dtw


class KMeansClusterer:
    """Soft-DTW k-means from scratch at every step (module docstring)."""

    def __init__(self, settings: Classifier):
        self.settings = settings
        self.dtype = getattr(torch, settings.dtype)

    def reset(self, envs: list[int]) -> None:
        """Environments ``envs`` start new episodes (nothing is carried between steps)."""

    def carried(self, shape: tuple[int, int, int, int, int]) -> dict[str, torch.Tensor]:
        """What is carried between steps, as tensors of fixed shapes for ``shape`` = (environments,
        series, clusters, longest series, channels): nothing here."""
        return {}

    def carry(self, carried: dict[str, torch.Tensor]) -> None:
        """Take up what ``carried`` returned."""

    def fit(self, series: torch.Tensor, n_clusters: int, random_states: list) -> SoftDTWKMeans:
        s = self.settings
        return SoftDTWKMeans(
            n_clusters=n_clusters, gamma=s.gamma, max_iter=s.max_iter, n_init=s.n_init,
            max_iter_barycenter=s.max_iter_barycenter, random_state=random_states, dtype=self.dtype,
        ).fit_batch(series)  # fmt: skip

    def labels(
        self, series: torch.Tensor, envs: list[int], n_clusters: int, random_states: list
    ) -> np.ndarray:
        """Cluster labels (G, N) of the problems series (G, N, T, d) of environments ``envs``, each
        seeded by its own ``random_states`` entry (numpy RandomState)."""
        return self.fit(series, n_clusters, random_states).labels_


class IncrementalClusterer(KMeansClusterer):
    """Warm-started soft-DTW k-means that carries each environment's clustering from step to step
    (module docstring). ``state[e]`` = (labels (N,), centers (k, T, d)) of environment e."""

    def __init__(self, settings: Classifier):
        super().__init__(settings)
        self.state: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def reset(self, envs: list[int]) -> None:
        for e in envs:
            self.state.pop(e, None)

    def carried(self, shape: tuple[int, int, int, int, int]) -> dict[str, torch.Tensor]:
        """Every environment's labels (E, N) and centers (E, k, T, d), zero-padded past their
        ``length`` (E,) (0: nothing carried, the next step starts from scratch)."""
        envs, n, k, longest, d = shape
        labels = torch.zeros(envs, n, dtype=torch.long)
        centers = torch.zeros(envs, k, longest, d, dtype=torch.float64)
        length = torch.zeros(envs, dtype=torch.long)
        for e, (lab, cen) in self.state.items():
            labels[e], length[e] = lab, cen.shape[1]
            centers[e, :, : cen.shape[1]] = cen
        return {"labels": labels, "centers": centers, "length": length}

    def carry(self, carried: dict[str, torch.Tensor]) -> None:
        self.state = {
            e: (carried["labels"][e].clone(), carried["centers"][e, :, :t].clone())
            for e, t in enumerate(carried["length"].tolist())
            if t > 0
        }

    def labels(
        self, series: torch.Tensor, envs: list[int], n_clusters: int, random_states: list
    ) -> np.ndarray:
        series = torch.as_tensor(series, dtype=torch.float64).detach()
        out = torch.empty(series.shape[:2], dtype=torch.long)
        warm = [
            g for g, e in enumerate(envs) if e in self.state and self.state[e][1].shape[1] <= series.shape[2]
        ]
        fresh = sorted(set(range(len(envs))) - set(warm))
        for length in sorted({self.state[envs[g]][1].shape[1] for g in warm}):
            group = [g for g in warm if self.state[envs[g]][1].shape[1] == length]
            labels, centers, failed = self._warm_start(
                series[group],
                torch.stack([self.state[envs[g]][0] for g in group]),
                torch.stack([self.state[envs[g]][1] for g in group]),
            )
            for row, g in enumerate(group):
                if failed[row]:
                    fresh.append(g)
                else:
                    out[g] = labels[row]
                    self.state[envs[g]] = (labels[row], centers[row])
        if fresh:
            fresh.sort()
            km = self.fit(series[fresh], n_clusters, [random_states[g] for g in fresh])
            for row, g in enumerate(fresh):
                labels = torch.as_tensor(km.labels_[row])
                out[g] = labels
                if not km.empty_cluster_[row]:  # an empty cluster cannot be carried: next step starts afresh
                    self.state[envs[g]] = (labels, torch.as_tensor(km.cluster_centers_[row]))
                else:
                    self.state.pop(envs[g], None)
        return out.numpy()

    def _warm_start(self, X: torch.Tensor, labels: torch.Tensor, centers: torch.Tensor):
        """Lloyd iterations on problems X (W, N, T, d) from the last step's labels (W, N) and
        centers (W, k, T0, d), T0 <= T. Returns labels (W, N), centers (W, k, T, d) and failed (W,)
        (a cluster went empty: that problem starts from scratch)."""
        s, k = self.settings, centers.shape[1]
        members = torch.nn.functional.one_hot(labels, k).transpose(1, 2).to(X.dtype)  # (W, k, N)
        new = X[:, :, centers.shape[2] :]
        grown = torch.einsum("wkn,wntd->wktd", members, new) / members.sum(-1)[..., None, None]
        centers = torch.cat([centers, grown], dim=2)
        failed = torch.zeros(len(X), dtype=torch.bool)
        active = torch.arange(len(X))
        for iteration in range(s.max_iter + 1):
            assigned = cdist_soft_dtw(
                X[active].to(self.dtype), centers[active].to(self.dtype), s.gamma
            ).argmin(-1)
            counts = torch.nn.functional.one_hot(assigned, k).sum(1)
            empty = (counts == 0).any(1)
            failed[active[empty]] = True
            settled = ~empty & (assigned == labels[active]).all(1)
            labels[active] = assigned
            moving = ~empty & ~settled
            active = active[moving]
            if len(active) == 0 or iteration == s.max_iter:
                break  # after max_iter updates the labels are those of the last assignment
            weights = torch.nn.functional.one_hot(labels[active], k).transpose(1, 2).to(X.dtype)
            centers[active] = softdtw_barycenter(
                X[active][:, None].expand(-1, k, -1, -1, -1), s.gamma, weights=weights, init=centers[active],
                max_iter=s.max_iter_barycenter, dtype=self.dtype,
            )  # fmt: skip
        return labels, centers, failed.numpy()
