"""Rigid-body dynamics and RK4: conservation, closed forms, order, and an independent integrator."""

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from vecsim.physics.dynamics import propagate, rk4_attitude, rotate_to_body


def quat_multiply(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Hamilton product of scalar-first quaternions (*S, 4): the reference for rotate_to_body."""
    pw, px, py, pz = p.unbind(-1)
    qw, qx, qy, qz = q.unbind(-1)
    return torch.stack(
        (
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ),
        dim=-1,
    )


INERTIA = np.array([[1200.0, 40.0, -25.0], [40.0, 2100.0, 60.0], [-25.0, 60.0, 2900.0]])


def momentum_and_energy(inertia, omega):
    h = np.einsum("ij,btj->bti", inertia, omega)
    return np.linalg.norm(h, axis=-1), 0.5 * (omega * h).sum(-1)


@pytest.mark.slow
def test_torque_free_conserves_momentum_and_energy():
    """|H| and kinetic energy to 1e-10 relative over 1000 s at 10 ms, float64."""
    omega0 = torch.tensor(
        [[0.05, -0.03, 0.02], [0.001, 0.08, 0.001], [-0.02, 0.01, 0.09]], dtype=torch.float64
    )
    omega = propagate(
        torch.tensor(INERTIA), omega0, torch.zeros(3, dtype=torch.float64), dt=0.01, steps=100_000
    ).numpy()
    h, energy = momentum_and_energy(INERTIA, omega)
    assert np.abs(h / h[:, :1] - 1).max() < 1e-10
    assert np.abs(energy / energy[:, :1] - 1).max() < 1e-10
    assert np.abs(omega[:, -1] - omega[:, 0]).max() > 1e-3  # the bodies really tumbled


def test_axisymmetric_closed_form():
    it, ia, w1, w3 = 2000.0, 800.0, 0.02, 0.1
    lam = (ia - it) / it * w3
    omega = propagate(
        torch.diag(torch.tensor([it, it, ia], dtype=torch.float64)),
        torch.tensor([[w1, 0.0, w3]], dtype=torch.float64),
        torch.zeros(3, dtype=torch.float64),
        dt=0.05,
        steps=4000,
    )[0].numpy()
    t = np.arange(4001) * 0.05
    expected = np.stack([w1 * np.cos(lam * t), w1 * np.sin(lam * t), np.full_like(t, w3)], -1)
    np.testing.assert_allclose(omega, expected, rtol=0, atol=1e-10)


def test_intermediate_axis_flips_and_major_axis_does_not():
    inertia = torch.diag(torch.tensor([100.0, 200.0, 300.0], dtype=torch.float64))
    omega0 = torch.tensor([[1e-4, 0.2, 1e-4], [1e-4, 1e-4, 0.2]], dtype=torch.float64)
    omega = propagate(inertia, omega0, torch.zeros(3, dtype=torch.float64), dt=0.05, steps=6000)
    assert omega[0, :, 1].min() < -0.19  # spin about the intermediate axis reverses
    assert omega[1, :, 2].min() > 0.199  # spin about the major axis stays


def test_rk4_is_fourth_order():
    omega0 = torch.tensor([[0.4, -0.3, 0.5]], dtype=torch.float64)
    torque = torch.tensor([30.0, -50.0, 20.0], dtype=torch.float64)
    inertia = torch.tensor(INERTIA)
    reference = propagate(inertia, omega0, torque, dt=0.2 / 64, steps=64 * 50)[0, -1]
    errors = [
        (propagate(inertia, omega0, torque, dt=dt, steps=round(10.0 / dt))[0, -1] - reference).norm().item()
        for dt in (0.2, 0.1)
    ]
    assert 14.0 < errors[0] / errors[1] < 18.0


def test_constant_torque_matches_dop853():
    inertia_inv = np.linalg.inv(INERTIA)
    torque = np.array([12.0, -7.0, 3.0])
    omega0 = np.array([0.01, 0.03, -0.02])

    def euler(_, w):
        return inertia_inv @ (torque - np.cross(w, INERTIA @ w))

    t = np.arange(3001) * 0.02
    ref = solve_ivp(euler, (0, 60.0), omega0, method="DOP853", rtol=1e-12, atol=1e-15, t_eval=t).y.T
    ours = propagate(
        torch.tensor(INERTIA), torch.tensor(omega0[None]), torch.tensor(torque), dt=0.02, steps=3000
    )[0].numpy()
    assert np.abs(ours - ref).max() < 1e-10 * np.abs(ref).max()


def test_quaternion_kinematics_and_rotation():
    # constant spin about body z: q(t) = (cos(wt/2), 0, 0, sin(wt/2))
    w, dt, steps = 0.3, 0.1, 100
    inertia_inv = torch.eye(3, dtype=torch.float64).expand(1, 3, 3)
    momentum = torch.tensor([[0.0, 0.0, w]], dtype=torch.float64)
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    for _ in range(steps):
        momentum, q = rk4_attitude(momentum, q, dt, inertia_inv, torch.zeros(3, dtype=torch.float64))
    angle = w * dt * steps
    np.testing.assert_allclose(q[0].numpy(), [np.cos(angle / 2), 0, 0, np.sin(angle / 2)], atol=1e-12)
    # the inertial x axis seen from a body turned by +angle about z
    body = rotate_to_body(q, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))[0].numpy()
    np.testing.assert_allclose(body, [np.cos(angle), -np.sin(angle), 0.0], atol=1e-12)
    # rotate_to_body(q) undoes the rotation by q: compare with q* (x) v (x) q
    g = torch.Generator().manual_seed(1)
    q = torch.randn(5, 4, generator=g, dtype=torch.float64)
    q = q / q.norm(dim=-1, keepdim=True)
    v = torch.randn(5, 3, generator=g, dtype=torch.float64)
    conj = q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=torch.float64)
    pure = torch.cat([torch.zeros(5, 1, dtype=torch.float64), v], -1)
    expected = quat_multiply(quat_multiply(conj, pure), q)[:, 1:]
    torch.testing.assert_close(rotate_to_body(q, v), expected, rtol=0, atol=1e-14)


def test_propagate_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"omega0 must have shape \(B, 3\)"):
        propagate(torch.eye(3), torch.zeros(3), torch.zeros(3), 0.1, 10)
    with pytest.raises(ValueError, match="inertia must have shape"):
        propagate(torch.eye(2), torch.zeros(1, 3), torch.zeros(3), 0.1, 10)
