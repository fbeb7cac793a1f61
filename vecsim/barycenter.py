"""Soft-DTW barycenters, many at once, each with tslearn's optimiser and stopping rule.

A barycenter minimises the weighted sum of soft-DTW values to its series,
``f(Z) = sum_i w_i soft_dtw(Z, X_i)`` (Cuturi and Blondel 2017, section 4). tslearn hands ``f`` and
its gradient to scipy's L-BFGS-B with ``tol`` (ftol = gtol = 1e-3), which in practice stops after one
or two iterations on the relative reduction of ``f``; a different optimiser (a fixed number of Adam
steps, say) lands on other centers. So each barycenter here is solved by scipy's own L-BFGS-B, on
its own stopping rule, while the objective evaluations of all of them run as one batched soft-DTW
call: every optimiser runs in a thread and ``_Lockstep`` gathers their evaluation requests, runs
them together, and hands each its answer.

Shapes: X (*P, n, T, d) series; weights (*P, n), zero for a series that is not a member;
init (*P, T, d); result (*P, T, d). One barycenter: X (n, T, d) -> (T, d).
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.optimize
import torch

from vecsim.softdtw import soft_dtw


class _Lockstep:
    """Evaluate the objectives of ``n`` optimisers together once all that are still running ask."""

    def __init__(self, n: int, evaluate):
        self._cv = threading.Condition()
        self._running = n
        self._waiting: dict[int, np.ndarray] = {}
        self._answers: dict[int, tuple] = {}
        self._evaluate = evaluate  # {index: z} -> {index: (f, grad)}
        self._error: BaseException | None = None

    def __call__(self, index: int, z: np.ndarray):
        with self._cv:
            self._waiting[index] = z
            self._run_if_complete()
            while index not in self._answers:
                if self._error is not None:
                    raise RuntimeError("batched barycenter evaluation failed") from self._error
                self._cv.wait()
            return self._answers.pop(index)

    def finished(self) -> None:
        with self._cv:
            self._running -= 1
            self._run_if_complete()

    def _run_if_complete(self) -> None:
        if self._waiting and len(self._waiting) == self._running:
            batch, self._waiting = self._waiting, {}
            try:
                self._answers.update(self._evaluate(batch))
            except BaseException as err:  # re-raised in every waiting optimiser
                self._error = err
            self._cv.notify_all()


def barycenter_objective(
    Z: torch.Tensor, X: torch.Tensor, weights: torch.Tensor, gamma: float, backend="auto"
):
    """f (m,) and df/dZ (m, T, d) of m barycenters Z (m, T, d) over X (m, n, T2, d), weights (m, n).

    Only pairs with a non-zero weight are computed.
    """
    owner, member = torch.nonzero(weights, as_tuple=True)
    Z = Z.detach().requires_grad_()
    values = soft_dtw(Z[owner], X[owner, member], gamma, backend=backend)
    f = torch.zeros(Z.shape[0], dtype=Z.dtype).index_add(0, owner, weights[owner, member] * values)
    (grad,) = torch.autograd.grad(f.sum(), Z)
    return f.detach(), grad


def softdtw_barycenter(
    X,
    gamma: float = 1.0,
    weights=None,
    init=None,
    max_iter: int = 50,
    tol: float = 1e-3,
    backend: str = "auto",
) -> torch.Tensor:
    """Soft-DTW barycenters (*P, T, d) of X (*P, n, T, d), float64, as tslearn's ``softdtw_barycenter``.

    ``weights`` (*P, n) default to ones (tslearn's choice; zero excludes a series); ``init``
    (*P, T, d) defaults to the weighted arithmetic mean of the series. ``max_iter`` and ``tol`` go
    to scipy's L-BFGS-B exactly as tslearn passes them; ``max_iter=0`` returns ``init``.
    """
    X = torch.as_tensor(X, dtype=torch.float64)
    if X.ndim < 3:
        raise ValueError(f"X must have shape (*P, n, T, d), got {tuple(X.shape)}")
    lead, n = X.shape[:-3], X.shape[-3]
    weights = (
        torch.ones(*lead, n, dtype=torch.float64)
        if weights is None
        else torch.as_tensor(weights, dtype=torch.float64)
    )
    if weights.shape != lead + (n,):
        raise ValueError(f"weights must have shape {tuple(lead + (n,))}, got {tuple(weights.shape)}")
    if (weights < 0).any() or not (weights.sum(-1) > 0).all():
        raise ValueError("weights must be >= 0 with at least one positive weight per barycenter")
    if init is None:
        init = (weights[..., None, None] * X).sum(-3) / weights.sum(-1)[..., None, None]
    init = torch.as_tensor(init, dtype=torch.float64)
    if init.shape[:-2] != lead or init.shape[-1] != X.shape[-1]:
        raise ValueError(
            f"init must have shape (*P, T, d) = {tuple(lead)} + (T, {X.shape[-1]}), got {tuple(init.shape)}"
        )
    if max_iter <= 0:
        return init.clone()

    m = int(np.prod(lead)) if lead else 1
    Xf, wf = X.reshape(m, n, *X.shape[-2:]), weights.reshape(m, n)
    shape = init.shape[-2:]
    start = init.reshape(m, -1).numpy()

    def evaluate(batch: dict) -> dict:
        index = sorted(batch)
        Z = torch.as_tensor(np.stack([batch[k] for k in index])).reshape(len(index), *shape)
        f, grad = barycenter_objective(Z, Xf[index], wf[index], gamma, backend)
        return {k: (float(f[r]), grad[r].reshape(-1).numpy()) for r, k in enumerate(index)}

    lockstep = _Lockstep(m, evaluate)
    solutions = [None] * m

    def solve(k: int) -> None:
        try:
            result = scipy.optimize.minimize(
                lambda z: lockstep(k, z), start[k], method="L-BFGS-B", jac=True, tol=tol,
                options=dict(maxiter=max_iter),
            )  # fmt: skip
            solutions[k] = result.x
        finally:
            lockstep.finished()

    threads = [threading.Thread(target=solve, args=(k,), daemon=True) for k in range(m)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if any(s is None for s in solutions):
        raise RuntimeError("a barycenter optimisation failed; see the chained exception above")
    return torch.as_tensor(np.stack(solutions)).reshape(init.shape)
