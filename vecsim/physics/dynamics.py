"""Batched attitude dynamics of the deployer: Euler's equation with wheel momentum, integrated by RK4.

Paper Eq. 3, ``I dw/dt + w x (I w + h_rw) + dh_rw/dt = M``, is integrated in its momentum form.
With ``H`` the total angular momentum (bus, payloads and rotors) in body axes,

    dH/dt = M_thr + M_mtq + M_dist - w x H
    w     = I_eff^-1 (H - G h)          I_eff = I - J G G^T
    dq/dt = q (x) (0, w) / 2

where ``I`` is the locked-wheel inertia about the composite centre of mass (``vecsim.inputs.massprops``),
``G`` (3, M) the wheel spin axes, ``J`` the rotor spin inertia, and ``h`` (M,) each rotor's absolute
spin momentum. The motor torque is internal: it moves momentum between ``G h`` and the bus and
never appears in ``dH/dt``, so momentum exchange with the wheels is exact by construction. One
convention throughout: ``h`` is absolute (``J`` times the rotor's inertial spin rate); the rotor rate
relative to the body, which the motor sees, is ``h / J - g . w``.

One RK4 step of ``dt`` (``step``):
  1. thruster valves and PWM solved exactly over the step -> step-mean thruster torque;
  2. each wheel motor advanced by its exact discretisation, giving ``h`` at t, t + dt/2, t + dt;
  3. RK4 on (H, q) with those wheel momenta, the constant torques and the magnetorquer torque
     ``m x B_body(q)`` evaluated at each stage; the quaternion is renormalised after the step.

State is a ``State`` named tuple of plain tensors with batch shape ``*S`` first; every function is
pure. Matrix-vector products are written as products and sums over the last axis, not matmuls, so
that each spacecraft's numbers are bit-identical whatever the batch it is simulated in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch

from vecsim.inputs.action import ActionLayout
from vecsim.inputs.manifest import Manifest
from vecsim.physics.actuators import (
    MotorDiscretisation,
    apply_2x2,
    magnetorquer_torque,
    pwm_on_time,
    thruster_torque,
    valve_step,
    wheel_axial_rate,
    wheel_momentum_in_body,
)
from vecsim.physics.noise import Realisation


# --------------------------------------------------------------------------- small batched algebra
def matvec(matrix: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
    """(*S, 3, 3) x (*S, 3) -> (*S, 3), elementwise so it is batch-size invariant."""
    return (matrix * vector[..., None, :]).sum(-1)


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a x b over the last axis; shapes broadcast, e.g. (*S, 3) x (3,)."""
    return torch.linalg.cross(*torch.broadcast_tensors(a, b), dim=-1)


def quat_times_vector(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """q (x) (0, v) for q (*S, 4) and a vector v (*S, 3): (-q_v . v, q_w v + q_v x v)."""
    w, u = q[..., :1], q[..., 1:]
    return torch.cat((-(u * v).sum(-1, keepdim=True), w * v + cross(u, v)), dim=-1)


def rotate_to_body(q: torch.Tensor, v_inertial: torch.Tensor) -> torch.Tensor:
    """Express an inertial vector (*S, 3) in body axes, q (*S, 4) scalar-first body -> inertial."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * cross(v_inertial, u)  # rotation by the conjugate quaternion
    return v_inertial + w * t + cross(t, u)


# --------------------------------------------------------------------------- state and plant
class State(NamedTuple):
    """Dynamic state of a batch of spacecraft (batch shape ``*S``).

    momentum (*S, 3) N m s: total angular momentum in body axes; quaternion (*S, 4): scalar-first,
    body -> inertial; wheel_momentum (*S, M) N m s: absolute rotor spin momenta; wheel_current
    (*S, M) A; valve (*S, N): valve openings in [0, 1].
    """

    momentum: torch.Tensor
    quaternion: torch.Tensor
    wheel_momentum: torch.Tensor
    wheel_current: torch.Tensor
    valve: torch.Tensor


def thruster_torques(thrusters, com: torch.Tensor | None, dtype, device) -> torch.Tensor:
    """Full-output torques: (3, N) N m for pure couples, else (*S, 3, N) about ``com`` (*S, 3) m
    (``vecsim.inputs.manifest.Thrusters``)."""
    if thrusters.torque is not None:
        return torch.as_tensor(thrusters.torque, dtype=dtype, device=device)
    if com is None:
        raise ValueError("thrusters given by position need the centres of mass (com) of the spacecraft")
    com = torch.as_tensor(com, dtype=dtype, device=device)
    positions = torch.as_tensor(thrusters.positions, dtype=dtype, device=device)
    forces = torch.as_tensor(thrusters.forces, dtype=dtype, device=device)
    arms = positions - com[..., None, :]  # (*S, N, 3)
    return torch.linalg.cross(arms, forces.expand_as(arms)).transpose(-1, -2)


@dataclass(frozen=True)
class Plant:
    """Everything the step needs that does not change during a run.

    inertia (*S, 3, 3) kg m^2 locked-wheel inertia about the CM per spacecraft; inertia_eff_inv
    (*S, 3, 3) the inverse of ``I - J G G^T``; realisation: the per-spacecraft actuation errors;
    the rest is shared by the batch (from the manifest).
    """

    inertia: torch.Tensor
    inertia_eff_inv: torch.Tensor
    realisation: Realisation
    thruster_matrix: torch.Tensor  # (3, N) or per spacecraft (*S, 3, N) N m at full output
    pwm_period: float  # s
    valve_time_constant: float  # s
    min_on_time: float  # s
    wheel_axes: torch.Tensor  # (M, 3) unit vectors, or per spacecraft (*S, M, 3)
    rotor_inertia: float  # kg m^2
    supply_voltage: float  # V
    motor: MotorDiscretisation
    max_dipole: float  # A m^2
    field_inertial: torch.Tensor  # (3,) T
    dt: float  # s
    min_on_smoothing: float = 0.0  # s; > 0: the smooth surrogate of the minimum on-time (pwm_on_time)

    @property
    def batch_shape(self) -> torch.Size:
        return self.inertia.shape[:-2]

    @property
    def n_thrusters(self) -> int:
        return self.thruster_matrix.shape[-1]

    @property
    def n_wheels(self) -> int:
        return self.wheel_axes.shape[-2]

    @property
    def layout(self) -> ActionLayout:
        return ActionLayout(self.n_thrusters, self.n_wheels)

    @property
    def action_size(self) -> int:
        return self.layout.size

    @classmethod
    def build(
        cls,
        manifest: Manifest,
        inertia: torch.Tensor,
        realisation: Realisation,
        dt: float | None = None,
        com: torch.Tensor | None = None,
        thruster_matrix: torch.Tensor | None = None,
        wheel_axes: torch.Tensor | None = None,
    ) -> Plant:
        """A plant for spacecraft of locked-wheel ``inertia`` (*S, 3, 3) about their centres of
        mass ``com`` (*S, 3) m in structural axes, which thrusters given by position need (their
        torque is (position - com) x force); dtype and device follow ``inertia``. A spacecraft as
        built (``vecsim.physics.hardware``) gives its own ``thruster_matrix`` (*S, 3, N) N m and
        ``wheel_axes`` (*S, M, 3) in place of the manifest's."""
        dtype, device = inertia.dtype, inertia.device
        wheels, thr, mtq = manifest.wheels, manifest.thrusters, manifest.magnetorquers
        dt = manifest.simulation.dt if dt is None else dt
        if not 0.0 < dt <= 1.0 / thr.pwm_frequency:
            raise ValueError(f"dt must be in (0, PWM period {1.0 / thr.pwm_frequency} s], got {dt}")
        axes = torch.as_tensor(wheels.axes, dtype=dtype, device=device) if wheel_axes is None else wheel_axes
        spin = wheels.rotor_inertia * (axes.transpose(-1, -2) @ axes)
        if thruster_matrix is None:
            thruster_matrix = thruster_torques(thr, com, dtype, device)
        return cls(
            inertia=inertia,
            inertia_eff_inv=torch.linalg.inv(inertia - spin),
            realisation=realisation,
            thruster_matrix=thruster_matrix,
            pwm_period=1.0 / thr.pwm_frequency,
            valve_time_constant=thr.valve_time_constant,
            min_on_time=thr.min_on_time,
            wheel_axes=axes,
            rotor_inertia=wheels.rotor_inertia,
            supply_voltage=wheels.supply_voltage,
            motor=MotorDiscretisation.build(
                wheels.rotor_inertia,
                wheels.motor_constant,
                wheels.resistance,
                wheels.inductance,
                wheels.friction,
                dt,
                dtype=dtype,
                device=device,
            ),
            max_dipole=mtq.max_dipole,
            field_inertial=torch.as_tensor(mtq.field_inertial, dtype=dtype, device=device),
            dt=dt,
        )

    @classmethod
    def of_configurations(
        cls,
        manifest: Manifest,
        configurations,
        realisation: Realisation,
        shape: tuple[int, ...],
        axis: int,
        dtype: torch.dtype = torch.float64,
        device=None,
    ) -> Plant:
        """A plant for spacecraft of batch ``shape`` whose ``axis`` runs over ``configurations``
        (``vecsim.inputs.massprops.Configuration``; one may stand for every index of that axis),
        each with its configuration's locked-wheel inertia and centre of mass."""
        view = [1] * len(shape)
        view[axis] = len(configurations)
        inertia = torch.stack([torch.as_tensor(c.massprops.inertia, dtype=dtype) for c in configurations])
        com = torch.stack([torch.as_tensor(c.massprops.com, dtype=dtype) for c in configurations])
        inertia = inertia.to(device).reshape(*view, 3, 3).expand(*shape, 3, 3)
        com = com.to(device).reshape(*view, 3).expand(*shape, 3)
        return cls.build(manifest, inertia, realisation, com=com)

    def split_action(self, action: torch.Tensor):
        """Physical commands from a normalised action (*S, A) (``vecsim.inputs.action``).

        Returns the thruster duty (*S, N) in [0, 1], the wheel voltage (*S, M) V and the dipole
        (*S, 3) A m^2. Each command is clipped to its range, then the wheel voltage and the dipole
        are multiplied by this spacecraft's actuation error; the H-bridge cannot apply more than
        its supply, so the voltage is clipped to [-Vs, Vs] after its error. The thrusters' output
        error multiplies their valve output in ``step``, not the duty.
        """
        duty, volts, rods = self.layout.split(action)
        r = self.realisation
        duty = duty.clamp(0.0, 1.0)
        vs = self.supply_voltage
        voltage = (volts.clamp(-1.0, 1.0) * vs * r.wheel_voltage_scale).clamp(-vs, vs)
        dipole = rods.clamp(-1.0, 1.0) * self.max_dipole
        return duty, voltage, dipole * r.dipole_scale


def initial_state(plant: Plant, omega0: torch.Tensor, quaternion: torch.Tensor | None = None) -> State:
    """Rest state at body rate ``omega0`` (*S, 3) rad/s: wheels not spinning relative to the body,
    no current, valves shut; attitude ``quaternion`` (*S, 4), identity by default."""
    shape = plant.batch_shape
    like = dict(dtype=plant.inertia.dtype, device=plant.inertia.device)
    omega0 = omega0.to(**like).expand(shape + (3,))
    if quaternion is None:
        quaternion = torch.zeros(shape + (4,), **like)
        quaternion[..., 0] = 1.0
    wheel_momentum = plant.rotor_inertia * wheel_axial_rate(plant.wheel_axes, omega0)
    return State(
        momentum=matvec(plant.inertia, omega0),
        quaternion=quaternion.to(**like).expand(shape + (4,)).clone(),
        wheel_momentum=wheel_momentum,
        wheel_current=torch.zeros(shape + (plant.n_wheels,), **like),
        valve=torch.zeros(shape + (plant.n_thrusters,), **like),
    )


def body_rates(plant: Plant, state: State) -> torch.Tensor:
    """Body angular rate (*S, 3) rad/s of ``state``."""
    return _body_rates(plant.inertia_eff_inv, plant.wheel_axes, state.momentum, state.wheel_momentum)


def wheel_speed(plant: Plant, state: State) -> torch.Tensor:
    """Rotor speed relative to the body (*S, M) rad/s."""
    omega = body_rates(plant, state)
    return state.wheel_momentum / plant.rotor_inertia - wheel_axial_rate(plant.wheel_axes, omega)


def _body_rates(inertia_eff_inv, wheel_axes, momentum, wheel_momentum) -> torch.Tensor:
    if wheel_momentum is None:
        return matvec(inertia_eff_inv, momentum)
    return matvec(inertia_eff_inv, momentum - wheel_momentum_in_body(wheel_axes, wheel_momentum))


# --------------------------------------------------------------------------- the integrator
def attitude_derivative(
    momentum: torch.Tensor,
    quaternion: torch.Tensor,
    wheel_momentum: torch.Tensor | None,
    inertia_eff_inv: torch.Tensor,
    wheel_axes: torch.Tensor | None,
    torque: torch.Tensor,
    dipole: torch.Tensor | None = None,
    field_inertial: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(dH/dt (*S, 3) N m, dq/dt (*S, 4) 1/s) of the momentum form of paper Eq. 3.

    ``torque`` (*S, 3) N m is the external torque apart from the magnetorquers, whose torque
    ``dipole x B_body(q)`` is added here when ``dipole`` (*S, 3) A m^2 is given.
    """
    omega = _body_rates(inertia_eff_inv, wheel_axes, momentum, wheel_momentum)
    if dipole is not None:
        torque = torque + magnetorquer_torque(dipole, rotate_to_body(quaternion, field_inertial))
    d_momentum = torque - cross(omega, momentum)
    d_quaternion = 0.5 * quat_times_vector(quaternion, omega)
    return d_momentum, d_quaternion


def rk4_attitude(
    momentum: torch.Tensor,
    quaternion: torch.Tensor,
    dt: float,
    inertia_eff_inv: torch.Tensor,
    torque: torch.Tensor,
    wheel_axes: torch.Tensor | None = None,
    wheel_momentum: tuple | None = None,
    dipole: torch.Tensor | None = None,
    field_inertial: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One classical RK4 step of (H, q); ``wheel_momentum`` = (h(t), h(t + dt/2), h(t + dt)) or None.

    The quaternion is renormalised after the step (the exact flow keeps |q| = 1).
    """
    h0, hm, h1 = wheel_momentum if wheel_momentum is not None else (None, None, None)
    args = (inertia_eff_inv, wheel_axes, torque, dipole, field_inertial)
    k1 = attitude_derivative(momentum, quaternion, h0, *args)
    k2 = attitude_derivative(momentum + 0.5 * dt * k1[0], quaternion + 0.5 * dt * k1[1], hm, *args)
    k3 = attitude_derivative(momentum + 0.5 * dt * k2[0], quaternion + 0.5 * dt * k2[1], hm, *args)
    k4 = attitude_derivative(momentum + dt * k3[0], quaternion + dt * k3[1], h1, *args)
    new_momentum = momentum + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    new_quaternion = quaternion + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    return new_momentum, new_quaternion / new_quaternion.norm(dim=-1, keepdim=True)


class StepOutput(NamedTuple):
    """What one step used, for costs: thruster_opening (*S, N) step-mean valve opening times the
    thruster's output scale; wheel_power (*S, M) W step-mean electrical power V i."""

    thruster_opening: torch.Tensor
    wheel_power: torch.Tensor


def step(plant: Plant, state: State, action: torch.Tensor, t_slot: float) -> tuple[State, StepOutput]:
    """Advance ``state`` by ``plant.dt`` under a normalised ``action`` (*S, N + M + 3).

    ``t_slot`` is the time since the start of the actuation slot (s), which is where the PWM
    carrier starts. Returns the new state and the step's actuator usage.
    """
    dt, r, motor = plant.dt, plant.realisation, plant.motor
    duty, voltage, dipole = plant.split_action(action)

    # 1. thrusters: exact valve response to the PWM command; the body gets the step-mean torque
    on_time = pwm_on_time(duty, plant.pwm_period, plant.min_on_time, plant.min_on_smoothing)
    valve, opening = valve_step(state.valve, on_time, t_slot, dt, plant.pwm_period, plant.valve_time_constant)
    output = opening * r.thruster_scale
    torque = thruster_torque(plant.thruster_matrix, output) + r.disturbance_torque

    # 2. wheels: exact motor discretisation with the body rate about each axis held over the step
    omega = body_rates(plant, state)
    axial = wheel_axial_rate(plant.wheel_axes, omega)
    h0, i0 = state.wheel_momentum, state.wheel_current
    h_mid, _ = apply_2x2(motor.phi_half, motor.gamma_half, h0, i0, voltage, axial)
    h1, i1 = apply_2x2(motor.phi, motor.gamma, h0, i0, voltage, axial)
    _, i_sum = apply_2x2(motor.psi, motor.lam, h0, i0, voltage, axial)  # integral of i over the step

    # 3. RK4 of the body with the wheels' momentum at the stage times
    momentum, quaternion = rk4_attitude(
        state.momentum,
        state.quaternion,
        dt,
        plant.inertia_eff_inv,
        torque,
        wheel_axes=plant.wheel_axes,
        wheel_momentum=(h0, h_mid, h1),
        dipole=dipole,
        field_inertial=plant.field_inertial,
    )
    new_state = State(momentum, quaternion, h1, i1, valve)
    return new_state, StepOutput(thruster_opening=output, wheel_power=voltage * i_sum / dt)


def propagate(
    inertia: torch.Tensor, omega0: torch.Tensor, torque: torch.Tensor, dt: float, steps: int
) -> torch.Tensor:
    """Body rates (B, steps + 1, 3) rad/s of rigid bodies under a constant body torque, by RK4.

    inertia (B, 3, 3) kg m^2 (or (3, 3), shared); omega0 (B, 3) rad/s; torque (B, 3) N m (or (3,));
    no actuators, no noise. ``steps`` steps of ``dt`` s; sample 0 is ``omega0``.
    """
    omega0 = torch.as_tensor(omega0)
    inertia = torch.as_tensor(inertia, dtype=omega0.dtype, device=omega0.device)
    torque = torch.as_tensor(torque, dtype=omega0.dtype, device=omega0.device)
    if omega0.ndim != 2 or omega0.shape[-1] != 3:
        raise ValueError(f"omega0 must have shape (B, 3), got {tuple(omega0.shape)}")
    if inertia.shape[-2:] != (3, 3):
        raise ValueError(f"inertia must have shape (B, 3, 3) or (3, 3), got {tuple(inertia.shape)}")
    if steps < 0 or dt <= 0:
        raise ValueError(f"need steps >= 0 and dt > 0, got steps={steps}, dt={dt}")
    batch = omega0.shape[:1]
    inertia = inertia.expand(batch + (3, 3))
    torque = torque.expand(batch + (3,))
    inertia_inv = torch.linalg.inv(inertia)
    momentum = matvec(inertia, omega0)
    quaternion = torch.zeros(batch + (4,), dtype=omega0.dtype, device=omega0.device)
    quaternion[..., 0] = 1.0
    out = [omega0]
    for _ in range(steps):
        momentum, quaternion = rk4_attitude(momentum, quaternion, dt, inertia_inv, torque)
        out.append(matvec(inertia_inv, momentum))
    return torch.stack(out, dim=1)
