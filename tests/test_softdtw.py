"""Soft-DTW values and gradients against tslearn, on both backends; stability; shapes and errors."""

import numpy as np
import pytest
import torch
from tslearn.metrics import cdist_soft_dtw as ts_cdist
from tslearn.metrics import cdist_soft_dtw_normalized as ts_cdist_normalized
from tslearn.metrics import dtw as ts_dtw
from tslearn.metrics import soft_dtw as ts_soft_dtw
from tslearn.metrics import soft_dtw_alignment

from vecsim.softdtw import metric as softdtw
from vecsim.softdtw.metric import cdist_soft_dtw, cdist_soft_dtw_normalized, soft_dtw

BACKENDS = ["torch"] + (["kernel"] if softdtw.KERNEL_BUILT else [])
GAMMAS = [1e-3, 0.01, 0.1, 1.0, 10.0]
SHAPES = [(7, 7, 1), (5, 9, 3), (12, 4, 2), (1, 6, 2), (1, 1, 1), (30, 25, 3)]


def tslearn_gradients(x, y, gamma):
    """d soft_dtw / dx and / dy from tslearn's expected alignment A: 2 sum_j A_ij (x_i - y_j)."""
    a, _ = soft_dtw_alignment(x, y, gamma=gamma)
    return 2 * (a.sum(1)[:, None] * x - a @ y), 2 * (a.sum(0)[:, None] * y - a.T @ x)


def relative(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("shape", SHAPES)
def test_values_and_gradients_match_tslearn(backend, shape):
    t1, t2, d = shape
    rng = np.random.default_rng(t1 * 100 + t2)
    x, y = rng.standard_normal((3, t1, d)), rng.standard_normal((3, t2, d))
    for gamma in GAMMAS:
        xt, yt = torch.tensor(x, requires_grad=True), torch.tensor(y, requires_grad=True)
        values = soft_dtw(xt, yt, gamma, backend=backend)
        values.sum().backward()
        for b in range(3):
            assert relative(values[b].item(), ts_soft_dtw(x[b], y[b], gamma=gamma)) < 1e-8
            gx, gy = tslearn_gradients(x[b], y[b], gamma)
            assert relative(xt.grad[b].numpy(), gx) < 1e-8, (gamma, "x")
            assert relative(yt.grad[b].numpy(), gy) < 1e-8, (gamma, "y")


@pytest.mark.parametrize("backend", BACKENDS)
def test_cdist_and_normalised_match_tslearn(backend):
    rng = np.random.default_rng(1)
    X, Y = rng.standard_normal((6, 10, 2)), rng.standard_normal((4, 8, 2))
    for gamma in (0.01, 1.0):
        ours = cdist_soft_dtw(torch.tensor(X), torch.tensor(Y), gamma, backend=backend).numpy()
        assert relative(ours, ts_cdist(X, Y, gamma=gamma)) < 1e-8
        ours = cdist_soft_dtw_normalized(torch.tensor(X), torch.tensor(Y), gamma, backend=backend).numpy()
        assert relative(ours, ts_cdist_normalized(X, Y, gamma=gamma)) < 1e-8
        ours = cdist_soft_dtw_normalized(torch.tensor(X), None, gamma, backend=backend).numpy()
        assert relative(ours, ts_cdist_normalized(X, gamma=gamma)) < 1e-8
        assert np.abs(np.diag(ours)).max() == 0.0


def test_cdist_over_independent_problems():
    rng = np.random.default_rng(2)
    X, Y = rng.standard_normal((3, 5, 6, 2)), rng.standard_normal((3, 4, 7, 2))
    ours = cdist_soft_dtw(torch.tensor(X), torch.tensor(Y), 0.5).numpy()
    assert ours.shape == (3, 5, 4)
    for p in range(3):
        assert relative(ours[p], ts_cdist(X[p], Y[p], gamma=0.5)) < 1e-8


@pytest.mark.parametrize("backend", BACKENDS)
def test_gradcheck(backend):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 5, 2, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(3, 7, 2, generator=g, dtype=torch.float64, requires_grad=True)
    for gamma in (0.05, 1.0):
        assert torch.autograd.gradcheck(lambda a, b, gm=gamma: soft_dtw(a, b, gm, backend=backend), (x, y))


def test_small_gamma_approaches_dtw():
    """sdtw <= DTW (squared cost) and sdtw >= DTW - gamma log(3) (T1 + T2): the soft-min bound."""
    rng = np.random.default_rng(3)
    x, y = rng.standard_normal((1, 15, 2)), rng.standard_normal((1, 11, 2))
    exact = ts_dtw(x[0], y[0]) ** 2
    for gamma in (1e-2, 1e-3, 1e-4):
        value = soft_dtw(torch.tensor(x), torch.tensor(y), gamma).item()
        assert exact - gamma * np.log(3) * 26 <= value <= exact + 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_finite_for_any_gamma_and_scale(backend, dtype):
    g = torch.Generator().manual_seed(4)
    for scale in (1e-6, 1.0, 1e6):
        for gamma in (1e-3, 1e-1, 1.0, 100.0):
            x = (torch.randn(4, 20, 3, generator=g) * scale).to(dtype).requires_grad_()
            y = (torch.randn(4, 17, 3, generator=g) * scale).to(dtype).requires_grad_()
            values = soft_dtw(x, y, gamma, backend=backend)
            values.sum().backward()
            assert torch.isfinite(values).all(), (scale, gamma)
            assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all(), (scale, gamma)


def test_float32_and_backends_agree():
    g = torch.Generator().manual_seed(5)
    x, y = (
        torch.randn(200, 40, 3, generator=g, dtype=torch.float64),
        torch.randn(200, 33, 3, generator=g, dtype=torch.float64),
    )
    reference = soft_dtw(x, y, 0.1, backend="torch")
    for backend in BACKENDS:
        assert relative(soft_dtw(x, y, 0.1, backend=backend).numpy(), reference.numpy()) < 1e-12
        single = soft_dtw(x.float(), y.float(), 0.1, backend=backend)
        assert single.dtype == torch.float32
        assert relative(single.double().numpy(), reference.numpy()) < 1e-4


@pytest.mark.parametrize("backend", BACKENDS)
def test_value_and_grad_x_equals_autograd_at_any_thread_count(backend):
    """The barycenters' laid-out entry point against soft_dtw's autograd, over a batch of several
    kernel blocks with a partial last one, split over 1 and 2 threads."""
    g = torch.Generator().manual_seed(6)
    x = torch.randn(150, 20, 3, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(150, 26, 3, generator=g, dtype=torch.float64)
    values = soft_dtw(x, y, 0.1, backend=backend)
    (grad,) = torch.autograd.grad(values.sum(), x)
    threads = torch.get_num_threads()
    try:
        results = []
        for n in (1, 2):
            torch.set_num_threads(n)
            results.append(softdtw.value_and_grad_x(*softdtw.to_layout(x.detach(), y), 0.1, backend))
    finally:
        torch.set_num_threads(threads)
    for v, gx in results:
        assert relative(v.numpy(), values.detach().numpy()) < 1e-12
        assert relative(gx.permute(2, 0, 1).numpy(), grad.numpy()) < 1e-12
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])


def test_bad_input_is_named():
    x = torch.zeros(2, 5, 3)
    with pytest.raises(ValueError, match=r"shape \(B, T, d\)"):
        soft_dtw(x[0], x[0])
    with pytest.raises(ValueError, match="must agree on the batch and feature sizes"):
        soft_dtw(x, torch.zeros(2, 5, 2))
    with pytest.raises(ValueError, match="gamma must be a finite number > 0, got 0"):
        soft_dtw(x, x, 0)
    with pytest.raises(ValueError, match="series must not be empty"):
        soft_dtw(torch.zeros(2, 0, 3), x)
    with pytest.raises(ValueError, match="backend must be one of"):
        soft_dtw(x, x, 1.0, backend="numba")
    with pytest.raises(ValueError, match=r"X and Y must have shapes \(\*P, n, T, d\)"):
        cdist_soft_dtw(torch.zeros(5, 3), None)
    with pytest.raises(ValueError, match=r"X \(2, 5, 3\) and Y \(2, 5, 2\) must agree on the feature size"):
        cdist_soft_dtw(x, torch.zeros(2, 5, 2))
    with pytest.raises(ValueError, match="series must not be empty, got lengths 0 and 5"):
        cdist_soft_dtw(torch.zeros(2, 0, 3), x)
    with pytest.raises(ValueError, match="gamma must be a finite number > 0, got 0"):
        cdist_soft_dtw(x, x, 0)


@pytest.mark.parametrize("backend", ["torch", "kernel"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_series_and_gamma_are_refused_on_both_backends(backend, bad):
    """Both backends refuse non-finite series and gamma, rather than answer differently (a huge
    finite number on the kernel, NaN on torch; gamma 0 divides by zero and inf gives -inf)."""
    from vecsim.softdtw.barycenter import softdtw_barycenter
    from vecsim.softdtw.kmeans import SoftDTWKMeans

    if backend == "kernel" and not softdtw.KERNEL_BUILT:
        pytest.skip("the C kernel was not built on this machine")
    x = torch.zeros(2, 5, 3, dtype=torch.float64)
    y = x.clone()
    y[1, 2, 0] = bad
    with pytest.raises(ValueError, match="y contain NaN or infinite values"):
        soft_dtw(x, y, 1.0, backend=backend)
    with pytest.raises(ValueError, match="contain NaN or infinite values"):
        cdist_soft_dtw(y, None, 1.0, backend=backend)
    for gamma in (0.0, -1.0, bad):
        with pytest.raises(ValueError, match="gamma must be a finite number > 0"):
            soft_dtw(x, x, gamma, backend=backend)
        with pytest.raises(ValueError, match="gamma must be a finite number > 0"):
            softdtw_barycenter(x, gamma)
        with pytest.raises(ValueError, match="gamma must be a finite number > 0"):
            SoftDTWKMeans(n_clusters=2, gamma=gamma).fit(x + torch.arange(2.0)[:, None, None])
    with pytest.raises(ValueError, match="X contain NaN or infinite values"):
        softdtw_barycenter(y)
    with pytest.raises(ValueError, match="expected floating-point x, got torch.int64"):
        soft_dtw(torch.zeros(2, 5, 3, dtype=torch.int64), x)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_matches_cpu():
    g = torch.Generator().manual_seed(6)
    x = torch.randn(64, 30, 3, generator=g, dtype=torch.float64)
    y = torch.randn(64, 20, 3, generator=g, dtype=torch.float64)
    xc = x.cuda().requires_grad_()
    values = soft_dtw(xc, y.cuda(), 0.1)
    values.sum().backward()
    xr = x.clone().requires_grad_()
    reference = soft_dtw(xr, y, 0.1)
    reference.sum().backward()
    assert relative(values.cpu().numpy(), reference.detach().numpy()) < 1e-10
    assert relative(xc.grad.cpu().numpy(), xr.grad.numpy()) < 1e-10


@pytest.mark.parametrize("backend", ["torch", "kernel"])
def test_editing_an_input_before_backward_is_an_error(backend):
    """A single pair's x is laid out without a copy, so the recursion keeps x itself; changing x
    in place between forward and backward must raise, not silently change the gradient (it did
    while the layout was kept outside ``ctx.save_for_backward``)."""
    if backend == "kernel" and not softdtw.KERNEL_BUILT:
        pytest.skip("the C kernel was not built on this machine")
    g = torch.Generator().manual_seed(8)
    leaf = torch.randn(1, 6, 2, dtype=torch.float64, generator=g, requires_grad=True)
    y = torch.randn(1, 7, 2, dtype=torch.float64, generator=g)
    x = leaf * 1.0
    value = soft_dtw(x, y, 0.5, backend=backend)
    with pytest.raises(RuntimeError, match="inplace"):  # torch refuses the edit itself, or backward
        x.add_(1.0)
        value.sum().backward()
