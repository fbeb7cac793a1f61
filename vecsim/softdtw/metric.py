"""Soft-DTW (Cuturi and Blondel, ICML 2017) in torch, batched over many pairs of series.

Value of a pair x (T1, d), y (T2, d) with squared Euclidean frame cost ``D[i, j] = |x_i - y_j|^2``
(no 1/2, as tslearn) and smoothing ``gamma > 0``:

    R[0, 0] = 0,  R[i, 0] = R[0, j] = +inf
    R[i, j] = D[i, j] + softmin_gamma(R[i-1, j-1], R[i-1, j], R[i, j-1])
    softmin_gamma(a, b, c) = -gamma log(exp(-a/gamma) + exp(-b/gamma) + exp(-c/gamma))
    soft_dtw(x, y) = R[T1, T2]

How it is computed. Cells on one anti-diagonal ``s = i + j`` depend only on the two diagonals
before it, so a whole diagonal of every pair in the batch is one vector operation. The recursion
is stored diagonal-major, ``Rd[s, i, b] = R[i, s - i]`` for pair b, so each diagonal reads
contiguous slices of the previous two; on diagonal s only the valid rows
``max(1, s - T2) <= i <= min(T1, s - 1)`` are touched. Everything runs on ``R / gamma``, which makes
the softmin a plain log-sum-exp. The gradient is the expected-alignment recursion of the paper
(their Algorithm 2), run over the same diagonals backwards in a custom ``autograd.Function``; it
never builds an autograd graph over the recursion.

Two implementations of that one algorithm, same layout, same results to round-off:

* ``"torch"``: each diagonal is a dozen tensor operations. Runs on any device (the CUDA path).
* ``"kernel"``: the fused CPU form in ``_kernel.c`` (built at install, vectorised over pairs
  with SIMD exp/log, in cache-sized blocks of pairs), run on ``torch.get_num_threads()`` threads
  of its own over ranges of pairs. Several times faster on the CPU; used by default there
  when it was built.

Shapes: x (B, T1, d), y (B, T2, d); values (B,). float32 and float64, CPU and CUDA.
"""

from __future__ import annotations

import math

import torch

from vecsim.inputs.limits import MAX_GAMMA, MIN_GAMMA

try:
    from vecsim.softdtw import _kernel
except ImportError:  # not compiled on this machine: the torch path serves
    _kernel = None

BACKENDS = ("auto", "torch", "kernel")
KERNEL_BUILT = _kernel is not None  # the C kernel was compiled at install

# Rows of x handled per diagonal are contiguous slices; "big" stands for +inf at the borders.
# It is finite so that 0 * big never makes a NaN, and small enough that sums along a path of
# length T1 + T2 cannot overflow.


def _big(dtype: torch.dtype, t1: int, t2: int) -> float:
    return torch.finfo(dtype).max / (8.0 * (t1 + t2 + 2))


def check_gamma(gamma) -> float:
    """gamma as a float, when it is a finite number > 0 (0 divides by zero, inf makes every value -inf)."""
    try:
        value = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be a finite number > 0, got {gamma!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"gamma must be a finite number > 0, got {gamma!r}")
    if value > MAX_GAMMA:
        raise ValueError(f"gamma must be at most {MAX_GAMMA:g} (a soft-min over everything), got {gamma!r}")
    if value < MIN_GAMMA:
        raise ValueError(f"gamma must be at least {MIN_GAMMA:g} (below it soft-DTW is DTW), got {gamma!r}")
    return value


def check_series(x: torch.Tensor, name: str = "series") -> None:
    """Refuse series that are not floating point or hold NaN or infinite values (the two backends
    would answer differently: a huge finite number on the kernel, NaN on torch)."""
    if not x.is_floating_point():
        raise ValueError(f"expected floating-point {name}, got {x.dtype}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contain NaN or infinite values")


def _check_lengths_and_values(x: torch.Tensor, y: torch.Tensor, names: tuple[str, str]) -> None:
    """Refuse empty series (T = 0, the second-last axis) and non-finite values in x or y."""
    if x.shape[-2] == 0 or y.shape[-2] == 0:
        raise ValueError(f"series must not be empty, got lengths {x.shape[-2]} and {y.shape[-2]}")
    check_series(x, names[0])
    if y is not x:
        check_series(y, names[1])


def _check_pair(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.ndim != 3 or y.ndim != 3:
        raise ValueError(f"x and y must have shape (B, T, d), got {tuple(x.shape)} and {tuple(y.shape)}")
    if x.shape[0] != y.shape[0] or x.shape[2] != y.shape[2]:
        raise ValueError(
            f"x {tuple(x.shape)} and y {tuple(y.shape)} must agree on the batch and feature sizes"
        )
    _check_lengths_and_values(x, y, ("x", "y"))


def _rows(s: int, t1: int, t2: int) -> tuple[int, int]:
    """First and last row i of the valid cells on anti-diagonal s (1-based cells)."""
    return max(1, s - t2), min(t1, s - 1)


def _diagonal_cost(xt, yr, s, lo, hi, t2, inv_gamma):
    """Scaled costs D[i, s - i] / gamma (rows lo..hi, B) and differences x_i - y_j (rows, d, B).

    xt: (T1, d, B) x in row-major time order; yr: (T2, d, B) y reversed in time, so that the
    y frames of one diagonal are a contiguous slice.
    """
    first = t2 - (s - lo)  # reversed index of y_(s - lo), 0-based
    diff = xt[lo - 1 : hi] - yr[first : first + hi - lo + 1]
    return diff.square().sum(1) * inv_gamma, diff


def _forward(xt, yr, gamma, keep):
    """Run the recursion; return R[T1, T2] / gamma (B,) and, if keep, all diagonals (K, T1 + 1, B)."""
    t1, t2, batch = xt.shape[0], yr.shape[0], xt.shape[2]
    inv_gamma = 1.0 / gamma
    big = _big(xt.dtype, t1, t2)
    n_diag = t1 + t2 + 1
    like = dict(dtype=xt.dtype, device=xt.device)
    if keep:
        rd = torch.full((n_diag, t1 + 1, batch), big, **like)
        rd[0, 0] = 0.0
        diag = rd.__getitem__
    else:
        ring = torch.full((3, t1 + 1, batch), big, **like)
        ring[0, 0] = 0.0

        def diag(s):
            return ring[s % 3]

    for s in range(2, n_diag):
        lo, hi = _rows(s, t1, t2)
        cost, _ = _diagonal_cost(xt, yr, s, lo, hi, t2, inv_gamma)
        a = diag(s - 2)[lo - 1 : hi]  # R[i-1, j-1]
        b = diag(s - 1)[lo - 1 : hi]  # R[i-1, j]
        c = diag(s - 1)[lo : hi + 1]  # R[i, j-1]
        m = torch.minimum(torch.minimum(a, b), c)
        total = (m - a).exp_() + (m - b).exp_() + (m - c).exp_()
        out = diag(s)
        if not keep:
            out.fill_(big)  # the ring slot still holds diagonal s - 3
        out[lo : hi + 1] = cost + m - total.log_()
    final = diag(n_diag - 1)[t1]
    return final, (rd if keep else None)


def _backward(xt, yr, rd, gamma):
    """Expected alignment E, accumulated straight into dR/dx (T1, d, B) and dR/dy reversed."""
    t1, t2, batch = xt.shape[0], yr.shape[0], xt.shape[2]
    inv_gamma = 1.0 / gamma
    n_diag = t1 + t2 + 1
    like = dict(dtype=xt.dtype, device=xt.device)
    grad_x = torch.zeros_like(xt)
    grad_yr = torch.zeros_like(yr)
    # E and S = R - D (the softmin part) on the two diagonals after the current one
    e_next = [torch.zeros(t1 + 2, batch, **like) for _ in range(2)]
    s_next = [torch.zeros(t1 + 2, batch, **like) for _ in range(2)]
    for s in range(n_diag - 1, 1, -1):
        lo, hi = _rows(s, t1, t2)
        cost, diff = _diagonal_cost(xt, yr, s, lo, hi, t2, inv_gamma)
        r = rd[s, lo : hi + 1]
        e1, e2 = e_next[(s + 1) % 2], e_next[s % 2]  # diagonals s + 1 and s + 2
        s1, s2 = s_next[(s + 1) % 2], s_next[s % 2]
        if s == n_diag - 1:
            e = torch.ones(1, batch, **like)
        else:
            # successors of (i, j): (i+1, j) and (i, j+1) on s + 1, (i+1, j+1) on s + 2.
            # Each weight is exp(S[succ] - R[i, j]) <= 1; clamping keeps unused slots at 0.
            down = e1[lo + 1 : hi + 2] * (s1[lo + 1 : hi + 2] - r).clamp_max_(0.0).exp_()
            right = e1[lo : hi + 1] * (s1[lo : hi + 1] - r).clamp_max_(0.0).exp_()
            diagonal = e2[lo + 1 : hi + 2] * (s2[lo + 1 : hi + 2] - r).clamp_max_(0.0).exp_()
            e = down + right + diagonal
        # this diagonal becomes "s + 1" for the next one; "s + 2" is overwritten in place
        target_e, target_s = e_next[s % 2], s_next[s % 2]
        target_e.zero_()
        target_e[lo : hi + 1] = e
        target_s.zero_()
        target_s[lo : hi + 1] = r - cost
        contribution = (2.0 * e).unsqueeze(1) * diff  # (rows, d, B)
        grad_x[lo - 1 : hi] += contribution
        first = t2 - (s - lo)
        grad_yr[first : first + hi - lo + 1] -= contribution
    return grad_x, grad_yr


def to_layout(x: torch.Tensor, y: torch.Tensor):
    """x (B, T1, d) -> (T1, d, B); y (B, T2, d) -> reversed (T2, d, B); both contiguous."""
    return x.permute(1, 2, 0).contiguous(), y.flip(1).permute(1, 2, 0).contiguous()


def _kernel_forward(xt, yr, gamma, keep):
    t1, d, nb = xt.shape
    t2 = yr.shape[0]
    rd = torch.empty((t1 + t2 + 1 if keep else 3, t1 + 1, nb), dtype=xt.dtype)
    out = torch.empty(nb, dtype=xt.dtype)
    _kernel.forward(
        xt.dtype == torch.float64, xt.data_ptr(), yr.data_ptr(), t1, t2, d, nb, 1.0 / gamma,
        _big(xt.dtype, t1, t2), rd.data_ptr(), keep, out.data_ptr(), torch.get_num_threads(),
    )  # fmt: skip
    return out, (rd if keep else None)


def _kernel_backward(xt, yr, rd, gamma):
    t1, d, nb = xt.shape
    grad_x, grad_yr = torch.zeros_like(xt), torch.zeros_like(yr)
    work = torch.empty((4, t1 + 2, nb), dtype=xt.dtype)
    _kernel.backward(
        xt.dtype == torch.float64, xt.data_ptr(), yr.data_ptr(), t1, yr.shape[0], d, nb, 1.0 / gamma,
        rd.data_ptr(), grad_x.data_ptr(), grad_yr.data_ptr(), work.data_ptr(), torch.get_num_threads(),
    )  # fmt: skip
    return grad_x, grad_yr


def value_and_grad_x(xt: torch.Tensor, yr: torch.Tensor, gamma: float, backend: str = "auto"):
    """Values (B,) and their gradients in x (T1, d, B) of pairs given in the layout of
    ``to_layout``: xt (T1, d, B), yr (T2, d, B) reversed in time.

    The barycenters' form of ``soft_dtw``: the series stay laid out between calls, and the kernel
    runs forward and backward block by block without storing the whole recursion.
    """
    backend = _resolve_backend(backend, xt)
    if backend == "torch":
        value, rd = _forward(xt, yr, gamma, keep=True)
        return value * gamma, _backward(xt, yr, rd, gamma)[0]
    t1, d, nb = xt.shape
    t2 = yr.shape[0]
    value, grad_x, grad_yr = torch.empty(nb, dtype=xt.dtype), torch.zeros_like(xt), torch.zeros_like(yr)
    _kernel.value_and_grad(
        xt.dtype == torch.float64, xt.data_ptr(), yr.data_ptr(), t1, t2, d, nb, 1.0 / gamma,
        _big(xt.dtype, t1, t2), value.data_ptr(), grad_x.data_ptr(), grad_yr.data_ptr(),
        torch.get_num_threads(),
    )  # fmt: skip
    return value * gamma, grad_x


def _resolve_backend(backend: str, x: torch.Tensor) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    fits = x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64)
    if backend == "kernel" and (_kernel is None or not fits):
        why = (
            "it was not built on this machine"
            if _kernel is None
            else f"it runs float32/float64 on the CPU, got {x.dtype} on {x.device}"
        )
        raise ValueError(f"backend 'kernel' is unavailable: {why}")
    if backend == "auto":
        return "kernel" if _kernel is not None and fits else "torch"
    return backend


class _SoftDTW(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, y, gamma, backend):
        swap = x.shape[1] > y.shape[1]  # the shorter series indexes the rows: fewer, wider diagonals
        if swap:
            x, y = y, x
        keep = any(ctx.needs_input_grad[:2])
        xt, yr = to_layout(x, y)
        forward = _kernel_forward if backend == "kernel" else _forward
        value, rd = forward(xt, yr, gamma, keep)
        if keep:  # save_for_backward: an in-place edit of x before backward is an error, not a wrong gradient
            ctx.save_for_backward(xt, yr, rd)
        ctx.gamma, ctx.swap, ctx.backend = gamma, swap, backend
        return value * gamma

    @staticmethod
    def backward(ctx, grad_output):
        backward = _kernel_backward if ctx.backend == "kernel" else _backward
        grad_xt, grad_yr = backward(*ctx.saved_tensors, ctx.gamma)
        scale = grad_output[None, None, :]
        grad_x = (grad_xt * scale).permute(2, 0, 1)
        grad_y = (grad_yr * scale).flip(0).permute(2, 0, 1)
        if ctx.swap:
            grad_x, grad_y = grad_y, grad_x
        return grad_x, grad_y, None, None


def soft_dtw(x: torch.Tensor, y: torch.Tensor, gamma: float = 1.0, backend: str = "auto") -> torch.Tensor:
    """Soft-DTW values (B,) of the pairs x (B, T1, d), y (B, T2, d); differentiable in x and y.

    Equals ``tslearn.metrics.soft_dtw(x[b], y[b], gamma)`` for each b. Lower ``gamma`` is closer to
    DTW; the value can be negative (soft-min of many paths). ``backend``: ``"auto"`` (the fused CPU
    kernel where it applies, else torch operations), ``"torch"`` or ``"kernel"``.
    """
    x, y = torch.as_tensor(x), torch.as_tensor(y)
    gamma = check_gamma(gamma)
    _check_pair(x, y)
    return _SoftDTW.apply(x, y, gamma, _resolve_backend(backend, x))


def cdist_soft_dtw(
    X: torch.Tensor,
    Y: torch.Tensor | None = None,
    gamma: float = 1.0,
    chunk: int = 16384,
    backend: str = "auto",
) -> torch.Tensor:
    """Soft-DTW between every series of X (n, T1, d) and of Y (m, T2, d) (Y = X if None): (n, m).

    With leading problem axes, X (*P, n, T1, d) and Y (*P, m, T2, d) give (*P, n, m), each problem
    on its own. Pairs are solved ``chunk`` at a time in one batched recursion.
    """
    X = torch.as_tensor(X)
    Y = X if Y is None else torch.as_tensor(Y)
    if X.ndim < 3 or Y.ndim != X.ndim or X.shape[:-3] != Y.shape[:-3]:
        raise ValueError(
            f"X and Y must have shapes (*P, n, T, d) with the same *P, got {tuple(X.shape)} "
            f"and {tuple(Y.shape)}"
        )
    if X.shape[-1] != Y.shape[-1]:
        raise ValueError(f"X {tuple(X.shape)} and Y {tuple(Y.shape)} must agree on the feature size")
    gamma = check_gamma(gamma)
    _check_lengths_and_values(X, Y, ("X", "Y"))  # once here: the pairs below repeat each series n or m times
    backend = _resolve_backend(backend, X)
    lead, n, m = X.shape[:-3], X.shape[-3], Y.shape[-3]
    xs = X.unsqueeze(-3).expand(*lead, n, m, *X.shape[-2:]).reshape(-1, *X.shape[-2:])
    ys = Y.unsqueeze(-4).expand(*lead, n, m, *Y.shape[-2:]).reshape(-1, *Y.shape[-2:])
    values = [
        _SoftDTW.apply(xs[k : k + chunk], ys[k : k + chunk], gamma, backend) for k in range(0, len(xs), chunk)
    ]
    return torch.cat(values).reshape(*lead, n, m)


def cdist_soft_dtw_normalized(
    X: torch.Tensor,
    Y: torch.Tensor | None = None,
    gamma: float = 1.0,
    chunk: int = 16384,
    backend: str = "auto",
) -> torch.Tensor:
    """The soft-DTW divergence ``sdtw(x, y) - (sdtw(x, x) + sdtw(y, y)) / 2`` for every pair: (*P, n, m).

    Equals ``tslearn.metrics.cdist_soft_dtw_normalized``; zero on the diagonal when Y is None.
    """
    X = torch.as_tensor(X)
    same = Y is None
    Y = X if same else torch.as_tensor(Y)
    cross = cdist_soft_dtw(X, Y, gamma, chunk, backend)
    if same:
        self_x = torch.diagonal(cross, dim1=-2, dim2=-1)
        self_y = self_x
    else:
        flat_x, flat_y = X.reshape(-1, *X.shape[-2:]), Y.reshape(-1, *Y.shape[-2:])
        self_x = soft_dtw(flat_x, flat_x, gamma, backend)
        self_y = soft_dtw(flat_y, flat_y, gamma, backend)
        self_x, self_y = self_x.reshape(X.shape[:-2]), self_y.reshape(Y.shape[:-2])
    return cross - 0.5 * (self_x.unsqueeze(-1) + self_y.unsqueeze(-2))
