"""The paper-style peer: one spacecraft at a time, plain numpy, the same model as ``vecsim``.

This is the baseline that benchmarks and like-for-like comparisons run against (the paper's own
simulator integrated one spacecraft at a time). It is written independently of the torch code, as
a scalar loop over numpy 3-vectors, but implements the same model and the same discretisation:
exact PWM valve integration, the exact zero-order-hold of each wheel motor, and RK4 on the total
angular momentum and the attitude quaternion. Given the same inputs it reproduces ``vecsim`` to
round-off (tested to 1e-9).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from vecsim.inputs.action import ActionLayout
from vecsim.inputs.manifest import Manifest


def _motor_matrices(manifest: Manifest, dt: float):
    w = manifest.wheels
    j, k, r, lh, b = w.rotor_inertia, w.motor_constant, w.resistance, w.inductance, w.friction
    a = np.array([[-b / j, k], [-k / (lh * j), -r / lh]])
    bm = np.array([[0.0, b], [1.0 / lh, k / lh]])

    def zoh(h):
        block = np.zeros((4, 4))
        block[:2, :2], block[:2, 2:] = a * h, bm * h
        e = expm(block)
        return e[:2, :2], e[:2, 2:]

    phi, gamma = zoh(dt)
    phi_half, gamma_half = zoh(dt / 2)
    psi = np.linalg.solve(a, phi - np.eye(2))
    lam = np.linalg.solve(a, psi - dt * np.eye(2)) @ bm
    return phi, gamma, phi_half, gamma_half, psi, lam


def _quat_mul(p, q):
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


class NumpySpacecraft:
    """One spacecraft of ``manifest`` with locked-wheel ``inertia`` (3, 3) and its actuation errors.

    ``thruster_scale`` (N,), ``wheel_voltage_scale`` (M,), ``dipole_scale`` (3,),
    ``disturbance_torque`` (3,) N m: as ``vecsim.physics.noise.Realisation`` for one spacecraft. ``com``
    (3,) m: its centre of mass, for thrusters given by position.
    """

    def __init__(
        self, manifest, inertia, thruster_scale, wheel_voltage_scale, dipole_scale, disturbance_torque,
        com=None,
    ):  # fmt: skip
        thr, whl = manifest.thrusters, manifest.wheels
        self.dt = manifest.simulation.dt
        self.A = np.asarray(thr.torque_about(com))
        self.period = 1.0 / thr.pwm_frequency
        self.tau = thr.valve_time_constant
        self.min_on = thr.min_on_time
        self.G = np.asarray(whl.axes)  # (M, 3)
        self.J = whl.rotor_inertia
        self.Vs = whl.supply_voltage
        self.m_max = manifest.magnetorquers.max_dipole
        self.B_in = np.asarray(manifest.magnetorquers.field_inertial)
        self.inertia = np.asarray(inertia)
        self.I_eff_inv = np.linalg.inv(self.inertia - self.J * self.G.T @ self.G)
        self.motor = _motor_matrices(manifest, self.dt)
        self.thr_scale = np.asarray(thruster_scale)
        self.v_scale = np.asarray(wheel_voltage_scale)
        self.d_scale = np.asarray(dipole_scale)
        self.dist = np.asarray(disturbance_torque)
        self.n_thr, self.n_whl = self.A.shape[1], self.G.shape[0]

    def reset(self, omega0):
        """Rest state at body rate omega0 (3,) rad/s: wheels at zero relative speed."""
        omega0 = np.asarray(omega0, dtype=np.float64)
        self.H = self.inertia @ omega0
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.h = self.J * (self.G @ omega0)
        self.i = np.zeros(self.n_whl)
        self.valve = np.zeros(self.n_thr)

    def omega(self, H=None, h=None):
        H = self.H if H is None else H
        h = self.h if h is None else h
        return self.I_eff_inv @ (H - self.G.T @ h)

    def wheel_speed(self):
        return self.h / self.J - self.G @ self.omega()

    def _valve(self, on_time, t0):
        """Exact first-order valve over [t0, t0 + dt] for each thruster; returns the mean opening."""
        dt, T, tau = self.dt, self.period, self.tau
        t1 = t0 + dt
        start = math.floor(t0 / T) * T
        mean = np.zeros(self.n_thr)
        for n in range(self.n_thr):
            u, integral = self.valve[n], 0.0
            marks = [t0, start + on_time[n], start + T, start + T + on_time[n], t1]
            marks = [min(max(m, t0), t1) for m in marks]
            for seg, c in enumerate((1.0, 0.0, 1.0, 0.0)):
                s = marks[seg + 1] - marks[seg]
                if tau > 0.0:
                    decay = -math.expm1(-s / tau)
                    integral += c * s + (u - c) * tau * decay
                    u += (c - u) * decay
                elif s > 0.0:
                    integral += c * s
                    u = c
            self.valve[n] = u
            mean[n] = integral / dt
        return mean

    def _derivative(self, H, q, h, torque, dipole):
        omega = self.omega(H, h)
        w, v = q[0], q[1:]
        t = 2.0 * np.cross(self.B_in, v)
        field_body = self.B_in + w * t + np.cross(t, v)
        total = torque + np.cross(dipole, field_body)
        return total - np.cross(omega, H), 0.5 * _quat_mul(q, np.concatenate([[0.0], omega]))

    def step(self, action, t_slot):
        """Advance one step under a normalised action (N + M + 3,); returns (opening, wheel power)."""
        dt = self.dt
        thr, whl, rods = ActionLayout(self.n_thr, self.n_whl).split(action)
        duty = np.clip(thr, 0.0, 1.0)
        voltage = np.clip(np.clip(whl, -1.0, 1.0) * self.Vs * self.v_scale, -self.Vs, self.Vs)
        dipole = np.clip(rods, -1.0, 1.0) * self.m_max * self.d_scale
        on = duty * self.period
        on = np.where(on < self.min_on, 0.0, on)
        opening = self._valve(on, t_slot) * self.thr_scale
        torque = self.A @ opening + self.dist
        phi, gamma, phi_half, gamma_half, psi, lam = self.motor
        axial = self.G @ self.omega()
        h_mid = (
            phi_half[0, 0] * self.h
            + phi_half[0, 1] * self.i
            + gamma_half[0, 0] * voltage
            + gamma_half[0, 1] * axial
        )
        h_end = phi[0, 0] * self.h + phi[0, 1] * self.i + gamma[0, 0] * voltage + gamma[0, 1] * axial
        i_end = phi[1, 0] * self.h + phi[1, 1] * self.i + gamma[1, 0] * voltage + gamma[1, 1] * axial
        i_sum = psi[1, 0] * self.h + psi[1, 1] * self.i + lam[1, 0] * voltage + lam[1, 1] * axial
        H, q = self.H, self.q
        k1 = self._derivative(H, q, self.h, torque, dipole)
        k2 = self._derivative(H + dt / 2 * k1[0], q + dt / 2 * k1[1], h_mid, torque, dipole)
        k3 = self._derivative(H + dt / 2 * k2[0], q + dt / 2 * k2[1], h_mid, torque, dipole)
        k4 = self._derivative(H + dt * k3[0], q + dt * k3[1], h_end, torque, dipole)
        self.H = H + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q = q + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.q = q / np.linalg.norm(q)
        self.h, self.i = h_end, i_end
        return opening, voltage * i_sum / dt

    def run_slot(self, action, n_steps, sample_every=1):
        """Hold ``action`` for ``n_steps`` steps from the start of a slot. Returns the body rates
        sampled after every ``sample_every``-th step (n_samples, 3), the thruster on-time (N,) s
        at full output and the wheels' electrical energy (M,) J."""
        action = np.asarray(action, dtype=np.float64)
        samples, on_time, energy = [], np.zeros(self.n_thr), np.zeros(self.n_whl)
        for k in range(n_steps):
            opening, power = self.step(action, k * self.dt)
            on_time += opening * self.dt
            energy += power * self.dt
            if (k + 1) % sample_every == 0:
                samples.append(self.omega())
        return np.array(samples), on_time, energy
