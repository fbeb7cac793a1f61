"""Soft-DTW k-means with tslearn's names and semantics, batched over independent problems.

``SoftDTWKMeans`` behaves as ``tslearn.clustering.TimeSeriesKMeans(metric="softdtw")`` (0.10), read
from its source:

* k-means++ seeding: first center ``rs.randint(n)``; then ``2 + int(log k)`` candidates drawn with
  probability proportional to the potential, the potential being the SQUARED soft-DTW to the
  closest center; the candidate with the lowest summed potential wins; centers are copies of series.
* Lloyd iterations: assign each series to the center of lowest soft-DTW; an empty cluster abandons
  this initialisation and starts a new one from the same random stream (at most
  ``max(n_init, 10)`` attempts); inertia = mean squared soft-DTW to the assigned center; each center
  becomes the soft-DTW barycenter of its members, started from itself
  (``vecsim.softdtw.barycenter.softdtw_barycenter``, with tslearn's L-BFGS-B and tol 1e-3); stop when the
  inertia changes by less than ``tol``.
* After the loop the labels are re-assigned with the final centers, while ``inertia_`` keeps the
  last value computed before the update (tslearn does the same). When that final assignment
  leaves a cluster empty, tslearn's ``fit`` raises ``EmptyClusterError`` after setting the
  labels and centers; ``fit`` here does the same, while ``fit_batch`` raises for no problem and
  marks those problems in ``empty_cluster_`` (an environment's reward scores its labels as they are).
* Initial centers may be shorter or longer than the series (soft-DTW compares any lengths); the
  centers keep their length, as in tslearn.

``fit_batch`` solves P problems X (P, N, T, d) in lockstep: every soft-DTW of every problem at one
step is one batched call, while each problem keeps its own random stream, its own restarts and its
own convergence. ``fit`` is ``fit_batch`` with P = 1, so a problem gives the same result alone or in
a batch.
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.utils import check_random_state

from vecsim.softdtw.barycenter import softdtw_barycenter
from vecsim.softdtw.metric import cdist_soft_dtw, check_gamma


class EmptyClusterError(ValueError):
    """The final assignment left a cluster without members (tslearn's error of the same name)."""


def _random_states(random_state, n: int) -> list[np.random.RandomState]:
    """One numpy RandomState per problem (sklearn's ``check_random_state`` of each seed).

    An int (or None) seeds every problem alike, as solving each alone with that seed would; a
    sequence gives one seed (or RandomState) per problem.
    """
    if isinstance(random_state, (list, tuple, np.ndarray)):
        if len(random_state) != n:
            raise ValueError(f"random_state has {len(random_state)} entries for {n} problems")
        seeds = list(random_state)
    else:
        seeds = [random_state] * n
    return [check_random_state(seed) for seed in seeds]


def _as_dataset(X, what: str = "X") -> torch.Tensor:
    X = torch.as_tensor(np.asarray(X) if not isinstance(X, torch.Tensor) else X)
    X = X.detach().to(dtype=torch.float64, device="cpu")
    if X.ndim == 3:
        return X
    raise ValueError(f"{what} must have shape (n_ts, sz, d), got {tuple(X.shape)}")


class SoftDTWKMeans(ClusterMixin, BaseEstimator):
    """k-means under soft-DTW, with ``tslearn.clustering.TimeSeriesKMeans``'s parameters.

    Parameters: ``n_clusters`` (3), ``gamma`` (1.0, tslearn's ``metric_params={"gamma": ...}``),
    ``max_iter`` (50), ``tol`` (1e-6), ``n_init`` (1), ``max_iter_barycenter`` (100),
    ``random_state`` (None, an int, a RandomState, or for ``fit_batch`` one of those per problem),
    ``init`` ("k-means++" or an array of initial centers (k, T, d), (P, k, T, d) for ``fit_batch``),
    ``backend`` (soft-DTW backend, see ``vecsim.softdtw.metric``), ``dtype`` (the precision of the soft-DTW
    evaluations: float64, tslearn's, or float32, about three times as fast).

    Fitted attributes after ``fit(X)`` with X (n, T, d): ``labels_`` (n,), ``cluster_centers_``
    (k, T, d), ``inertia_`` (float), ``n_iter_`` (int). After ``fit_batch(X)`` with X (P, N, T, d)
    the same names hold arrays with a leading P axis, and ``empty_cluster_`` (P,) marks the
    problems whose final assignment left a cluster empty (where ``fit`` raises
    ``EmptyClusterError``). ``inertia_`` is inf for a problem whose every initialisation hit an
    empty cluster during the iterations.
    """

    def __init__(
        self,
        n_clusters: int = 3,
        gamma: float = 1.0,
        max_iter: int = 50,
        tol: float = 1e-6,
        n_init: int = 1,
        max_iter_barycenter: int = 100,
        random_state=None,
        init="k-means++",
        backend: str = "auto",
        dtype=torch.float64,
    ):
        self.n_clusters = n_clusters
        self.gamma = gamma
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.max_iter_barycenter = max_iter_barycenter
        self.random_state = random_state
        self.init = init
        self.backend = backend
        self.dtype = dtype

    # ------------------------------------------------------------------ public API
    def fit(self, X, y=None) -> SoftDTWKMeans:
        """Cluster X (n_ts, sz, d). Raises ``EmptyClusterError`` (with the attributes set) when the
        final assignment leaves a cluster empty, as tslearn does."""
        X = _as_dataset(X)
        init = self.init if isinstance(self.init, str) else np.asarray(self.init)[None]
        result = self._fit_problems(X[None], _random_states(self.random_state, 1), init)
        self.labels_, self.cluster_centers_, self.inertia_, self.n_iter_ = (
            result[0][0],
            result[1][0],
            float(result[2][0]),
            int(result[3][0]),
        )
        self._batched = False
        if result[4][0]:
            empty = sorted(set(range(self.n_clusters)) - set(self.labels_.tolist()))
            raise EmptyClusterError(
                f"the final assignment left cluster(s) {empty} empty (tslearn raises the same error here)"
            )
        return self

    def fit_batch(self, X) -> SoftDTWKMeans:
        """Cluster P independent problems X (P, N, sz, d) at once; attributes gain a leading P axis."""
        X = torch.as_tensor(np.asarray(X) if not isinstance(X, torch.Tensor) else X)
        if X.ndim != 4:
            raise ValueError(f"fit_batch needs X of shape (P, N, sz, d), got {tuple(X.shape)}")
        X = X.detach().to(dtype=torch.float64, device="cpu")
        init = self.init if isinstance(self.init, str) else np.asarray(self.init)
        self.labels_, self.cluster_centers_, self.inertia_, self.n_iter_, self.empty_cluster_ = (
            self._fit_problems(X, _random_states(self.random_state, X.shape[0]), init)
        )
        self._batched = True
        return self

    def predict(self, X) -> np.ndarray:
        """Index of the closest center for each series: X (n, T, d) -> (n,), or after ``fit_batch``
        X (P, n, T, d) -> (P, n)."""
        if not hasattr(self, "cluster_centers_"):
            raise RuntimeError("this SoftDTWKMeans is not fitted yet: call fit or fit_batch first")
        if self._batched:
            X = torch.as_tensor(np.asarray(X), dtype=torch.float64)
            if X.ndim != 4 or X.shape[0] != self.cluster_centers_.shape[0]:
                raise ValueError(
                    f"after fit_batch, X must be (P={self.cluster_centers_.shape[0]}, n, sz, d), "
                    f"got {tuple(X.shape)}"
                )
            return self._assign(X, torch.as_tensor(self.cluster_centers_))[0].numpy()
        X = _as_dataset(X)
        return self._assign(X[None], torch.as_tensor(self.cluster_centers_)[None])[0][0].numpy()

    # ------------------------------------------------------------------ the algorithm
    def _cdist(self, X: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
        """Soft-DTW (P, n, m) of X (P, n, T, d) to Y (P, m, T', d), computed in ``dtype``, as float64."""
        return cdist_soft_dtw(X.to(self.dtype), Y.to(self.dtype), self.gamma, backend=self.backend).double()

    def _assign(self, X: torch.Tensor, centers: torch.Tensor):
        """Labels (P, N) and soft-DTW to every center (P, N, k)."""
        dists = self._cdist(X, centers)
        return dists.argmin(-1), dists

    def _kmeans_plusplus(self, X: torch.Tensor, states: list) -> torch.Tensor:
        """tslearn's ``_k_init_metric`` for each problem of X (P, N, T, d); distances batched."""
        n_problems, n = X.shape[:2]
        k = self.n_clusters
        trials = 2 + int(np.log(k))
        rows = torch.arange(n_problems)
        first = torch.tensor([rs.randint(n) for rs in states])
        chosen = [first]
        closest = (self._cdist(X[rows, first][:, None], X)[:, 0] ** 2).numpy()
        potential = closest.sum(1)
        for _ in range(1, k):
            candidates = np.empty((n_problems, trials), dtype=np.int64)
            for p, rs in enumerate(states):
                draws = rs.random_sample(trials) * potential[p]
                ids = np.searchsorted(np.cumsum(closest[p], dtype=np.float64), draws)
                candidates[p] = np.clip(ids, None, n - 1)
            cand = torch.as_tensor(candidates)
            to_candidates = self._cdist(X[rows[:, None], cand], X)
            to_candidates = np.minimum(closest[:, None, :], to_candidates.numpy() ** 2)
            pots = to_candidates.sum(2)
            best = pots.argmin(1)
            potential = pots[np.arange(n_problems), best]
            closest = to_candidates[np.arange(n_problems), best]
            chosen.append(cand[rows, torch.as_tensor(best)])
        return X[rows[:, None], torch.stack(chosen, 1)].clone()

    def _lloyd(self, X: torch.Tensor, centers: torch.Tensor):
        """Run Lloyd iterations on problems X (P, N, T, d) from ``centers`` (P, k, T, d), each until
        its own convergence. Returns centers, inertia (P,), iterations (P,), failed (P,) (an empty
        cluster ended that initialisation)."""
        n_problems, n = X.shape[:2]
        k = self.n_clusters
        inertia = np.full(n_problems, np.inf)
        old = np.full(n_problems, np.inf)
        iterations = np.zeros(n_problems, dtype=np.int64)
        failed = np.zeros(n_problems, dtype=bool)
        active = np.arange(n_problems)
        for it in range(self.max_iter):
            if len(active) == 0:
                break
            labels, dists = self._assign(X[active], centers[active])
            counts = torch.nn.functional.one_hot(labels, k).sum(1)  # (a, k)
            empty = (counts == 0).any(1).numpy()
            failed[active[empty]] = True
            keep = ~empty
            active, labels, dists = active[keep], labels[keep], dists[keep]
            if len(active) == 0:
                break
            assigned = dists.gather(-1, labels[..., None])[..., 0]
            inertia[active] = (assigned**2).sum(-1).numpy() / n
            members = torch.nn.functional.one_hot(labels, k).transpose(1, 2).to(torch.float64)  # (a, k, N)
            series = X[active][:, None].expand(-1, k, -1, -1, -1)
            centers[active] = softdtw_barycenter(
                series,
                self.gamma,
                weights=members,
                init=centers[active],
                max_iter=self.max_iter_barycenter,
                backend=self.backend,
                dtype=self.dtype,
            )
            iterations[active] = it + 1
            done = np.abs(old[active] - inertia[active]) < self.tol
            old[active] = inertia[active]
            active = active[~done]
        return centers, inertia, iterations, failed

    def _fit_problems(self, X: torch.Tensor, states: list, init):
        n_problems, n = X.shape[:2]
        k = self.n_clusters
        if not 1 <= k <= n:
            raise ValueError(f"n_clusters must be in 1..{n} (the number of series), got {k}")
        check_gamma(self.gamma)
        if not torch.isfinite(X).all():
            raise ValueError("X contains NaN or infinite values")
        given, length = None, X.shape[2]
        if not isinstance(init, str):
            given = torch.as_tensor(init, dtype=torch.float64)
            if given.ndim != 4 or given.shape[:2] != (n_problems, k) or given.shape[3] != X.shape[3]:
                raise ValueError(
                    f"init must have shape ({k}, sz, {X.shape[3]}) per problem (any length sz), "
                    f"got {tuple(given.shape)}"
                )
            if not torch.isfinite(given).all():
                raise ValueError("init contains NaN or infinite values")
            length = given.shape[2]
        elif init != "k-means++":
            raise ValueError(f"init must be 'k-means++' or an array of centers, got {init!r}")

        best_centers = torch.zeros(n_problems, k, length, X.shape[3], dtype=torch.float64)
        best_inertia = np.full(n_problems, np.inf)
        n_iter = np.zeros(n_problems, dtype=np.int64)
        successes = np.zeros(n_problems, dtype=np.int64)
        attempts = np.zeros(n_problems, dtype=np.int64)
        max_attempts = max(self.n_init, 10)
        last_centers = best_centers.clone()
        while True:
            todo = np.nonzero((successes < self.n_init) & (attempts < max_attempts))[0]
            if len(todo) == 0:
                break
            attempts[todo] += 1
            if given is not None:
                centers = given[todo].clone()
            else:
                centers = self._kmeans_plusplus(X[todo], [states[p] for p in todo])
            centers, inertia, iterations, failed = self._lloyd(X[todo], centers)
            last_centers[todo] = centers
            ok = ~failed
            successes[todo[ok]] += 1
            better = ok & (inertia < best_inertia[todo])
            best_inertia[todo[better]] = inertia[better]
            best_centers[todo[better]] = centers[better]
            n_iter[todo[better]] = iterations[better]
        fitted = np.isfinite(best_inertia)
        centers = torch.where(torch.as_tensor(fitted)[:, None, None, None], best_centers, last_centers)
        labels, _ = self._assign(X, centers)
        counts = torch.nn.functional.one_hot(labels, k).sum(1)
        empty = fitted & (counts == 0).any(1).numpy()  # tslearn checks only a successful fit
        return labels.numpy(), centers.numpy(), best_inertia, n_iter, empty
