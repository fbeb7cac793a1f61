"""Actuator models: PWM cold-gas thrusters with valve lag, DC-motor reaction wheels, magnetorquers.

Both fast blocks are solved exactly over an integration step, so the RK4 integrator of the body
(``vecsim.physics.dynamics``) only sees slow quantities:

* Thrusters (paper Eqs. 7-8): the PWM command is piecewise constant in time and the valve is a
  first-order low-pass, so the valve opening and its integral over a step have closed forms. The
  body receives the step-mean torque, which carries the exact impulse of every pulse, whatever
  the PWM switching instants within the step.
* Wheels (paper Eqs. 9-10): with the body rate held over the step, each motor is a linear 2-state
  system (rotor momentum, current). Its zero-order-hold discretisation is exact and stable at
  any step, which matters because the electrical time constant L/R is milliseconds.

Shapes: ``*S`` is any batch shape; ``N`` thrusters, ``M`` wheels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


def thruster_torque(torque_matrix: torch.Tensor, output: torch.Tensor) -> torch.Tensor:
    """Body torque (*S, 3) N m from thruster outputs (*S, N) in [0, 1]: ``A v`` (paper Eq. 7).

    ``torque_matrix`` is (3, N) N m at full output, or per spacecraft (*S, 3, N). Written as a
    product and a sum over N (not a matmul) so that every spacecraft's result is bit-identical
    whatever the batch size.
    """
    return (output[..., None, :] * torque_matrix).sum(-1)


def pwm_on_time(
    duty: torch.Tensor, period: float, min_on_time: float, smoothing: float = 0.0
) -> torch.Tensor:
    """On-time (*S, N) s per PWM period for duties (*S, N) in [0, 1] (paper Eq. 8).

    A pulse shorter than ``min_on_time`` cannot open the valve and is dropped (Basilisk's
    minimum on-time rule). ``smoothing`` > 0 (s) replaces that jump by the smooth surrogate
    ``on * sigmoid((on - min_on_time) / smoothing)``, whose gradient leads a duty below the
    threshold up to it (``agents.design``); 0 is the exact rule.
    """
    on = duty.clamp(0.0, 1.0) * period
    if smoothing > 0.0:
        return on * torch.sigmoid((on - min_on_time) / smoothing)
    return torch.where(on < min_on_time, torch.zeros_like(on), on)


def valve_step(
    valve: torch.Tensor,
    on_time: torch.Tensor,
    t0: float,
    dt: float,
    period: float,
    time_constant: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advance valve openings over ``[t0, t0 + dt]`` under PWM; return (opening at the end, mean).

    valve: (*S, N) opening in [0, 1] at ``t0``; on_time: (*S, N) s of each period that the valve
    is commanded open, the command being open during ``[kT, kT + on_time)`` of period k;
    ``t0``: s since the PWM carrier started (the start of the slot), a float or a 0-dim tensor;
    ``dt <= period``.

    The valve obeys ``tau du/dt = c(t) - u``. On a segment of length s with constant command c,
    ``u(s) = c + (u0 - c) exp(-s / tau)`` and its integral is
    ``c s + (u0 - c) tau (1 - exp(-s / tau))``. The window holds at most four such segments:
    on until ``k0 T + on``, off until ``(k0 + 1) T``, on until ``(k0 + 1) T + on``, then off.
    ``tau = 0`` is an ideal valve.
    """
    t0 = torch.as_tensor(t0, dtype=on_time.dtype, device=on_time.device)  # a tensor: one compiled graph
    t1 = t0 + dt
    start = torch.floor(t0 / period) * period
    edges = (
        (on_time + start).clamp(t0, t1),
        (start + period).expand_as(on_time).clamp(t0, t1),
        (on_time + start + period).clamp(t0, t1),
    )
    bounds = (t0.expand_as(on_time), *edges, t1.expand_as(on_time))
    integral = torch.zeros_like(valve)
    for segment, command in enumerate((1.0, 0.0, 1.0, 0.0)):
        length = bounds[segment + 1] - bounds[segment]
        if time_constant > 0.0:
            decay = -torch.expm1(-length / time_constant)  # 1 - exp(-s / tau)
            integral = integral + command * length + (valve - command) * time_constant * decay
            valve = valve + (command - valve) * decay
        else:
            integral = integral + command * length
            valve = torch.where(length > 0.0, torch.full_like(valve, command), valve)
    return valve, integral / dt


@dataclass(frozen=True)
class MotorDiscretisation:
    """Exact step matrices of one DC-motor reaction wheel (all wheels share the motor).

    State ``x = [h, i]``: rotor spin momentum about its axis (N m s, absolute: inertial rate times
    rotor inertia J) and motor current (A). Input ``u = [V, w]``: terminal voltage (V) and the
    body rate about the wheel axis ``w = g . omega`` (rad/s), held over the step. With the rotor
    rate relative to the body ``Omega = h / J - w``:

        dh/dt = K i - b Omega                 (paper Eq. 9, torque on the rotor)
        L di/dt = V - K Omega - R i           (paper Eq. 9, back-EMF from the relative rate)

    so ``dx/dt = A x + B u`` with constant A, B. Over a step h: ``x(h) = Phi x0 + Gamma u``
    (``phi_half``/``gamma_half`` for h/2), and the step mean ``xbar = (Psi x0 + Lambda u) / h``.
    """

    phi: torch.Tensor  # (2, 2)
    gamma: torch.Tensor  # (2, 2)
    phi_half: torch.Tensor
    gamma_half: torch.Tensor
    psi: torch.Tensor
    lam: torch.Tensor

    @classmethod
    def build(
        cls,
        rotor_inertia: float,
        motor_constant: float,
        resistance: float,
        inductance: float,
        friction: float,
        dt: float,
        dtype=torch.float64,
        device=None,
    ) -> MotorDiscretisation:
        j, k, r, l_, b = rotor_inertia, motor_constant, resistance, inductance, friction
        a = torch.tensor([[-b / j, k], [-k / (l_ * j), -r / l_]], dtype=torch.float64)
        bmat = torch.tensor([[0.0, b], [1.0 / l_, k / l_]], dtype=torch.float64)

        def zoh(h: float) -> tuple[torch.Tensor, torch.Tensor]:
            block = torch.zeros(4, 4, dtype=torch.float64)
            block[:2, :2], block[:2, 2:] = a * h, bmat * h
            e = torch.linalg.matrix_exp(block)
            return e[:2, :2], e[:2, 2:]

        phi, gamma = zoh(dt)
        phi_half, gamma_half = zoh(0.5 * dt)
        a_inv = torch.linalg.inv(a)
        eye = torch.eye(2, dtype=torch.float64)
        psi = a_inv @ (phi - eye)  # integral of exp(A s) over [0, dt]
        lam = a_inv @ (psi - dt * eye) @ bmat  # integral of Gamma(s) over [0, dt]
        mats = (phi, gamma, phi_half, gamma_half, psi, lam)
        return cls(*(m.to(dtype=dtype, device=device) for m in mats))


def apply_2x2(
    m: torch.Tensor, n: torch.Tensor, x0: torch.Tensor, x1: torch.Tensor, u0, u1
) -> tuple[torch.Tensor, torch.Tensor]:
    """``m @ [x0, x1] + n @ [u0, u1]`` elementwise over (*S, M) tensors (bit-exact per element)."""
    y0 = m[0, 0] * x0 + m[0, 1] * x1 + n[0, 0] * u0 + n[0, 1] * u1
    y1 = m[1, 0] * x0 + m[1, 1] * x1 + n[1, 0] * u0 + n[1, 1] * u1
    return y0, y1


def wheel_axial_rate(wheel_axes: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    """Body rate about each wheel axis (*S, M) rad/s; wheel_axes (M, 3) or (*S, M, 3), omega (*S, 3)."""
    return (omega[..., None, :] * wheel_axes).sum(-1)


def wheel_momentum_in_body(wheel_axes: torch.Tensor, wheel_momentum: torch.Tensor) -> torch.Tensor:
    """Sum of rotor spin momenta as a body vector (*S, 3) N m s; wheel_momentum (*S, M)."""
    return (wheel_momentum[..., :, None] * wheel_axes).sum(-2)


def magnetorquer_torque(dipole: torch.Tensor, field_body: torch.Tensor) -> torch.Tensor:
    """Torque (*S, 3) N m of a dipole (*S, 3) A m^2 in a field (*S, 3) T, both in body axes."""
    return torch.linalg.cross(*torch.broadcast_tensors(dipole, field_body), dim=-1)
