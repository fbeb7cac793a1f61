"""Soft-DTW barycenters, many at once, each with tslearn's optimiser and stopping rule.

A barycenter minimises the weighted sum of soft-DTW values to its series,
``f(Z) = sum_i w_i soft_dtw(Z, X_i)`` (Cuturi and Blondel 2017, section 4). tslearn hands ``f`` and
its gradient to scipy's L-BFGS-B with ``tol`` (ftol = gtol = 1e-3), which in practice stops after one
or two iterations on the relative reduction of ``f``; a different optimiser (a fixed number of Adam
steps, say) lands on other centers. So each barycenter here is solved by scipy's own compiled
L-BFGS-B routine (``setulb``), driven by reverse communication exactly as
``scipy.optimize.minimize(method="L-BFGS-B")`` drives it, each on its own stopping rule, while the
objective evaluations that all of them ask for at one round are one batched soft-DTW call.

Shapes: X (*P, n, T, d) series; weights (*P, n), zero for a series that is not a member;
init (*P, T, d); result (*P, T, d). One barycenter: X (n, T, d) -> (T, d).
"""

from __future__ import annotations

import numpy as np
import torch

# scipy's L-BFGS-B kernel, the routine behind scipy.optimize.minimize(method="L-BFGS-B"). Its
# reverse-communication interface is private, hence the pinned scipy range in pyproject.toml;
# tests/test_barycenter.py checks this driver against scipy.optimize.minimize itself.
from scipy.optimize import _lbfgsb
from threadpoolctl import ThreadpoolController

from vecsim.softdtw.metric import check_gamma, check_series, value_and_grad_x

_controller: ThreadpoolController | None = None


def _blas_controller() -> ThreadpoolController:
    """threadpoolctl's view of the loaded BLAS libraries, found once (a search reads
    /proc/self/maps, which costs more than a small clustering)."""
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller


class _LBFGSB:
    """One L-BFGS-B minimisation, advanced request by request, as scipy's ``_minimize_lbfgsb``.

    Settings are scipy's defaults under ``minimize(..., tol=tol, options={"maxiter": maxiter})``:
    maxcor 10, ftol = gtol = tol (factr = ftol / eps), maxls 20, maxfun 15000, no bounds.
    """

    MAXCOR, MAXLS, MAXFUN = 10, 20, 15000

    def __init__(self, x0: np.ndarray, maxiter: int, tol: float):
        n, m = x0.size, self.MAXCOR
        self.x = np.array(x0, dtype=np.float64).ravel()
        self.f = np.array(0.0, dtype=np.float64)
        self.g = np.zeros(n, dtype=np.float64)
        self._bounds = (np.zeros(n, np.float64), np.zeros(n, np.float64), np.zeros(n, np.int32))
        self._wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
        self._iwa = np.zeros(3 * n, np.int32)
        self._task, self._ln_task = np.zeros(2, np.int32), np.zeros(2, np.int32)
        self._lsave, self._isave, self._dsave = np.zeros(4, np.int32), np.zeros(44, np.int32), np.zeros(29)
        self._factr, self._pgtol, self._maxiter = tol / np.finfo(float).eps, tol, maxiter
        self.nit, self.nfev = 0, 0

    def wants_evaluation(self) -> bool:
        """Run the routine until it asks for f and g at ``self.x`` (True) or has stopped (False)."""
        low, up, nbd = self._bounds
        while True:
            _lbfgsb.setulb(
                self.MAXCOR, self.x, low, up, nbd, self.f, self.g, self._factr, self._pgtol,
                self._wa, self._iwa, self._task, self._lsave, self._isave, self._dsave,
                self.MAXLS, self._ln_task,
            )  # fmt: skip
            if self._task[0] == 3:  # evaluate f and g at x
                return True
            if self._task[0] != 1:  # converged, or stopped
                return False
            self.nit += 1  # a new iteration: scipy's wrapper applies maxiter and maxfun here
            if self.nit >= self._maxiter:
                self._task[:] = (5, 504)
            elif self.nfev > self.MAXFUN:
                self._task[:] = (5, 502)

    def tell(self, f: float, g: np.ndarray) -> None:
        self.f = np.array(f, dtype=np.float64)
        self.g = np.asarray(g, dtype=np.float64)
        self.nfev += 1


class _Members:
    """The (barycenter, member) pairs of m barycenters over X (m, n, T2, d) with weights (m, n),
    laid out once for the soft-DTW kernel; ``objective`` evaluates any subset of barycenters."""

    def __init__(self, X: torch.Tensor, weights: torch.Tensor, dtype=torch.float64):
        self.owner, member = torch.nonzero(weights, as_tuple=True)  # sorted by owner
        self.weight = weights[self.owner, member].to(dtype)
        self.yr = X[self.owner, member].to(dtype).flip(1).permute(1, 2, 0).contiguous()  # (T2, d, pairs)
        self.m = weights.shape[0]

    def objective(self, Z: torch.Tensor, which: torch.Tensor, gamma: float, backend="auto"):
        """f (w,) and df/dZ (w, T, d) of the barycenters ``which`` (w,), ascending, at Z (w, T, d)."""
        if len(which) == self.m:  # every barycenter, as in the first rounds: no selection
            pair_row, weight, yr = self.owner, self.weight, self.yr
        else:
            row = torch.full((self.m,), -1, dtype=torch.long)
            row[which] = torch.arange(len(which))
            pair_row = row[self.owner]
            pairs = torch.nonzero(pair_row >= 0)[:, 0]
            pair_row, weight, yr = pair_row[pairs], self.weight[pairs], self.yr.index_select(2, pairs)
        zt = Z.permute(1, 2, 0).index_select(2, pair_row).to(yr.dtype).contiguous()  # (T, d, pairs)
        values, grad = value_and_grad_x(zt, yr, gamma, backend)
        f = torch.zeros(len(which), dtype=Z.dtype).index_add_(0, pair_row, (weight * values).to(Z.dtype))
        g = torch.zeros(*Z.shape[1:], len(which), dtype=Z.dtype).index_add_(
            2, pair_row, (grad * weight).to(Z.dtype)
        )
        return f, g.permute(2, 0, 1).contiguous()


def barycenter_objective(
    Z: torch.Tensor, X: torch.Tensor, weights: torch.Tensor, gamma: float, backend="auto"
):
    """f (m,) and df/dZ (m, T, d) of m barycenters Z (m, T, d) over X (m, n, T2, d), weights (m, n).

    Only pairs with a non-zero weight are computed.
    """
    return _Members(X, weights).objective(Z, torch.arange(Z.shape[0]), gamma, backend)


def softdtw_barycenter(
    X,
    gamma: float = 1.0,
    weights=None,
    init=None,
    max_iter: int = 50,
    tol: float = 1e-3,
    backend: str = "auto",
    dtype=torch.float64,
) -> torch.Tensor:
    """Soft-DTW barycenters (*P, T, d) of X (*P, n, T, d), float64, as tslearn's ``softdtw_barycenter``.

    ``weights`` (*P, n) default to ones (tslearn's choice; zero excludes a series); ``init``
    (*P, T, d) defaults to the weighted arithmetic mean of the series. ``max_iter`` and ``tol`` go
    to scipy's L-BFGS-B exactly as tslearn passes them; ``max_iter=0`` returns ``init``. ``dtype``
    is the precision of the soft-DTW evaluations (float32 runs about three times as fast); the
    optimiser itself works in float64 either way.
    """
    X = torch.as_tensor(X, dtype=torch.float64)
    check_series(X, "X")
    gamma = check_gamma(gamma)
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
    check_series(init, "init")
    if init.shape[:-2] != lead or init.shape[-1] != X.shape[-1]:
        raise ValueError(
            f"init must have shape (*P, T, d) = {tuple(lead)} + (T, {X.shape[-1]}), got {tuple(init.shape)}"
        )
    if max_iter <= 0:
        return init.clone()

    m = int(np.prod(lead)) if lead else 1
    Xf, wf = X.reshape(m, n, *X.shape[-2:]), weights.reshape(m, n)
    shape = init.shape[-2:]
    solvers = [_LBFGSB(z, max_iter, tol) for z in init.reshape(m, -1).numpy()]
    # setulb's tiny BLAS calls on a multi-threaded OpenBLAS fight torch's threads for the cores
    # (measured: 10x slower on 2 cores); one BLAS thread is what these 3 x T vectors need.
    members = _Members(Xf, wf, dtype)
    with _blas_controller().limit(limits=1, user_api="blas"):
        waiting = [k for k, solver in enumerate(solvers) if solver.wants_evaluation()]
        while waiting:
            Z = torch.as_tensor(np.stack([solvers[k].x for k in waiting])).reshape(len(waiting), *shape)
            f, grad = members.objective(Z, torch.as_tensor(waiting), gamma, backend)
            f, grad = f.tolist(), grad.reshape(len(waiting), -1).numpy()
            for row, k in enumerate(waiting):
                solvers[k].tell(f[row], grad[row])
            waiting = [k for k in waiting if solvers[k].wants_evaluation()]
    return torch.as_tensor(np.stack([solver.x for solver in solvers])).reshape(init.shape)
