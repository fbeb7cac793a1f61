"""Batched soft-DTW barycenters against tslearn and against scipy.optimize.minimize itself."""

import numpy as np
import pytest
import scipy.optimize
import torch
from tslearn.barycenters import softdtw_barycenter as ts_barycenter

from vecsim.softdtw.barycenter import barycenter_objective, softdtw_barycenter


def objective(z, X, gamma, weights=None):
    w = torch.ones(1, len(X), dtype=torch.float64) if weights is None else torch.as_tensor(weights)[None]
    f, _ = barycenter_objective(torch.as_tensor(z)[None], torch.as_tensor(X)[None], w, gamma)
    return f.item()


@pytest.mark.parametrize("gamma", [0.1, 1.0])
def test_matches_tslearn_from_the_same_init(gamma):
    rng = np.random.default_rng(0)
    X = rng.standard_normal((5, 8, 25, 2)).cumsum(2) * 0.3
    init = X[:, 0] + 0.1
    ours = softdtw_barycenter(X, gamma=gamma, init=init, max_iter=100).numpy()
    for p in range(5):
        ref = ts_barycenter(X[p], gamma=gamma, init=init[p], max_iter=100)
        f_ours, f_ref = objective(ours[p], X[p], gamma), objective(ref, X[p], gamma)
        assert abs(f_ours - f_ref) <= 1e-6 * abs(f_ref)
        np.testing.assert_allclose(ours[p], ref, rtol=0, atol=1e-8)


def test_driver_equals_scipy_minimize_with_weights_and_unequal_lengths():
    rng = np.random.default_rng(1)
    X = rng.standard_normal((3, 6, 12, 3))
    weights = rng.uniform(0.5, 2.0, (3, 6))
    weights[1, :2] = 0.0  # two series are not members of barycenter 1
    init = rng.standard_normal((3, 9, 3))  # shorter than the series
    ours = softdtw_barycenter(X, gamma=0.5, weights=weights, init=init, max_iter=30).numpy()
    for p in range(3):

        def fun(z, p=p):
            zt = torch.as_tensor(z.reshape(9, 3))[None]
            f, g = barycenter_objective(
                zt, torch.as_tensor(X[p])[None], torch.as_tensor(weights[p])[None], 0.5
            )
            return f.item(), g[0].reshape(-1).numpy()

        ref = scipy.optimize.minimize(
            fun, init[p].ravel(), method="L-BFGS-B", jac=True, tol=1e-3, options=dict(maxiter=30)
        )
        np.testing.assert_allclose(ours[p].ravel(), ref.x, rtol=0, atol=1e-12)


def test_defaults_shapes_and_errors():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((4, 10, 2))
    one = softdtw_barycenter(X, gamma=1.0, max_iter=5)
    assert one.shape == (10, 2) and one.dtype == torch.float64
    ref = ts_barycenter(X, gamma=1.0, max_iter=5)  # both start from the arithmetic mean
    assert abs(objective(one.numpy(), X, 1.0) - objective(ref, X, 1.0)) <= 1e-6 * abs(objective(ref, X, 1.0))
    assert torch.equal(softdtw_barycenter(X, max_iter=0), torch.as_tensor(X).mean(0))
    with pytest.raises(ValueError, match="weights must have shape"):
        softdtw_barycenter(X, weights=np.ones(3))
    with pytest.raises(ValueError, match="at least one positive weight"):
        softdtw_barycenter(X, weights=np.zeros(4))
    with pytest.raises(ValueError, match="init must have shape"):
        softdtw_barycenter(X, init=np.zeros((10, 3)))
