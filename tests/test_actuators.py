"""Thrusters (PWM, valve lag), reaction wheels (DC motor, stiff block) and magnetorquers."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from vecsim.physics.actuators import magnetorquer_torque, pwm_on_time, thruster_torque, valve_step
from vecsim.physics.dynamics import Plant, body_rates, initial_state, rotate_to_body, step, wheel_speed
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import run_slot

F64 = torch.float64


def nominal_plant(manifest, stage=0, batch=1, dt=None):
    inertia = torch.as_tensor(manifest.configuration(stage).massprops.inertia, dtype=F64).expand(batch, 3, 3)
    return Plant.build(manifest, inertia, draw_realisation(manifest, (batch,), None), dt=dt)


def run_valve(duty, period, tau, dt, n_steps, min_on=0.0):
    on = pwm_on_time(torch.tensor(duty, dtype=F64), period, min_on)
    valve = torch.zeros_like(on)
    means, ends = [], []
    for k in range(n_steps):
        valve, mean = valve_step(valve, on, k * dt, dt, period, tau)
        means.append(mean)
        ends.append(valve)
    return torch.stack(means), torch.stack(ends)


@pytest.mark.parametrize("dt", [0.1, 0.07, 0.5])
def test_pwm_mean_over_whole_periods_is_duty(dt):
    """Ideal valve: every whole carrier period delivers duty x full output, whatever the step."""
    duty = [0.0, 0.05, 0.3, 0.5, 0.93, 1.0]
    period = 0.5
    means, _ = run_valve(duty, period, tau=0.0, dt=dt, n_steps=round(7 * 3.5 / dt))
    impulse = means.cumsum(0) * dt  # integral of opening up to the end of each step
    for k in (1, 2, 3):
        steps = round(k * 3.5 / dt)  # 3.5 s = 7 periods, a whole number of steps for these dt
        torch.testing.assert_close(
            impulse[steps - 1] / (steps * dt), torch.tensor(duty, dtype=F64), rtol=0, atol=1e-12
        )
    torque = thruster_torque(
        torch.diag(torch.tensor([18.0, 45.0, 45.0], dtype=F64)),
        torch.tensor([0.3, 0.5, 1.0], dtype=F64),
    )
    torch.testing.assert_close(torque, torch.tensor([5.4, 22.5, 45.0], dtype=F64))


def test_valve_lag_is_first_order_with_the_stated_time_constant():
    tau, dt = 0.02, 0.005
    _, ends = run_valve([1.0], period=0.5, tau=tau, dt=dt, n_steps=40)
    t = (np.arange(40) + 1) * dt
    np.testing.assert_allclose(ends[:, 0].numpy(), 1 - np.exp(-t / tau), rtol=0, atol=1e-14)
    # with lag, each period's integral is the on-time minus tau times the change of opening
    duty, period = 0.3, 0.5
    means, ends = run_valve([duty], period, tau, dt=0.1, n_steps=50)
    per_period = means[:, 0].reshape(10, 5).sum(1) * 0.1
    start = torch.cat([torch.zeros(1, dtype=F64), ends[4::5, 0][:-1]])
    expected = duty * period - tau * (ends[4::5, 0] - start)
    torch.testing.assert_close(per_period, expected, rtol=0, atol=1e-14)
    assert abs(per_period[-1].item() - duty * period) < 1e-9  # periodic steady state


def test_minimum_on_time_drops_short_pulses():
    on = pwm_on_time(torch.tensor([0.01, 0.039, 0.041, 1.2, -0.5], dtype=F64), 0.5, 0.02)
    torch.testing.assert_close(on, torch.tensor([0.0, 0.0, 0.0205, 0.5, 0.0], dtype=F64))


def test_magnetorquer_torque_is_perpendicular_to_field(deployer):
    g = torch.Generator().manual_seed(3)
    dipole = torch.randn(64, 3, generator=g, dtype=F64) * 400
    q = torch.randn(64, 4, generator=g, dtype=F64)
    q = q / q.norm(dim=-1, keepdim=True)
    field = rotate_to_body(q, torch.as_tensor(deployer.magnetorquers.field_inertial, dtype=F64))
    torque = magnetorquer_torque(dipole, field)
    assert (torque * field).sum(-1).abs().max() < 1e-12 * torque.norm(dim=-1).max() * field.norm(dim=-1).max()
    assert torque.norm(dim=-1).max() > 1e-3


def test_zero_action_gives_zero_actuator_torque(deployer):
    """Nominal spacecraft at rest, null action: nothing moves, to the last bit."""
    plant = nominal_plant(deployer, batch=2)
    state = initial_state(plant, torch.zeros(3, dtype=F64))
    duty, voltage, dipole = plant.split_action(torch.zeros(2, plant.action_size, dtype=F64))
    assert not duty.any() and not voltage.any() and not dipole.any()
    final, _, usage = run_slot(plant, state, torch.zeros(plant.action_size, dtype=F64), 50, 1)
    assert not final.momentum.any() and not final.wheel_momentum.any() and not final.wheel_current.any()
    assert not usage.thruster_on_time.any() and not usage.wheel_energy.any()
    torch.testing.assert_close(final.quaternion, state.quaternion, rtol=0, atol=0)


def test_wheel_voltage_error_never_exceeds_the_supply(deployer):
    """A wheel whose voltage error is +5% applies the full supply at full command, not 105% of it;
    at half command it applies 52.5%. The numpy peer does the same."""
    from eval.bench.numpy_sim import NumpySpacecraft

    plant = nominal_plant(deployer, batch=1)
    scale = torch.tensor([[1.05, 0.95, 1.05, 1.0]], dtype=F64)
    plant = dataclasses.replace(
        plant, realisation=dataclasses.replace(plant.realisation, wheel_voltage_scale=scale)
    )
    action = torch.zeros(1, plant.action_size, dtype=F64)
    action[0, plant.layout.wheels] = torch.tensor([1.0, -1.0, 0.5, -1.0], dtype=F64)
    _, voltage, _ = plant.split_action(action)
    vs = deployer.wheels.supply_voltage
    torch.testing.assert_close(voltage[0], torch.tensor([vs, -0.95 * vs, 0.525 * vs, -vs], dtype=F64))
    craft = NumpySpacecraft(
        deployer, plant.inertia[0].numpy(), np.ones(6), scale[0].numpy(), np.ones(3), np.zeros(3)
    )
    craft.reset(np.zeros(3))
    _, _, energy = craft.run_slot(action[0].numpy(), 20)
    state = initial_state(plant, torch.zeros(1, 3, dtype=F64))
    _, _, usage = run_slot(plant, state, action, 20, 1)
    np.testing.assert_allclose(energy, usage.wheel_energy[0].numpy(), rtol=1e-9)  # as the peer test


def test_wheel_spin_up_conserves_total_angular_momentum(deployer):
    plant = nominal_plant(deployer)
    omega0 = torch.tensor([2e-4, -1e-4, 3e-4], dtype=F64)
    state = initial_state(plant, omega0)
    h0 = rotate_to_body(
        state.quaternion * torch.tensor([1.0, -1, -1, -1], dtype=F64), state.momentum
    )  # inertial
    action = torch.zeros(plant.action_size, dtype=F64)
    action[6:10] = torch.tensor([1.0, -0.6, 0.3, 1.0])
    for _ in range(3):  # 3 slots of 5 s
        state, _, _ = run_slot(plant, state, action, 50, 10)
    inertial = rotate_to_body(state.quaternion * torch.tensor([1.0, -1, -1, -1], dtype=F64), state.momentum)
    assert (inertial - h0).norm() / h0.norm() < 1e-10
    assert (state.momentum.norm() / h0.norm() - 1).abs() < 1e-12
    # the momentum really moved from the bus into the wheels: rotors several rad/s, bus rate changed
    assert wheel_speed(plant, state).abs().min() > 1.0
    assert (body_rates(plant, state) - omega0).norm() > 1e-4


def test_steady_wheel_speed_equals_motor_analytic_value(deployer):
    """Steady state of Eqs. 9-10: K i = b Omega and V = K Omega + R i -> Omega = K V / (K^2 + b R)."""
    wheels = dataclasses.replace(deployer.wheels, rotor_inertia=0.01)  # 40 s mechanical time constant
    manifest = dataclasses.replace(deployer, wheels=wheels)
    plant = nominal_plant(manifest, dt=0.5)
    state = initial_state(plant, torch.zeros(3, dtype=F64))
    action = torch.zeros(plant.action_size, dtype=F64)
    action[6:10] = torch.tensor([1.0, 0.5, -0.25, 0.0])
    state, _, _ = run_slot(plant, state, action, 2000, 2000)  # 1000 s
    k, r, b = wheels.motor_constant, wheels.resistance, wheels.friction
    voltage = action[6:10] * wheels.supply_voltage
    torch.testing.assert_close(
        wheel_speed(plant, state)[0], k * voltage / (k * k + b * r), rtol=1e-7, atol=1e-9
    )
    torch.testing.assert_close(state.wheel_current[0], b * voltage / (k * k + b * r), rtol=1e-7, atol=1e-9)


def reference_wheel_ode(manifest, inertia, voltage, omega0, t_end):
    """Independent fine reference: the rate form of Eq. 3 with Eqs. 9-10, solved by Radau (stiff)."""
    w = manifest.wheels
    g, j, k, r, lh, b = (
        w.axes,
        w.rotor_inertia,
        w.motor_constant,
        w.resistance,
        w.inductance,
        w.friction,
    )
    m = len(g)
    inertia_eff = inertia - j * g.T @ g

    def rhs(_, x):
        omega, rel, cur = x[:3], x[3 : 3 + m], x[3 + m :]
        h_total = inertia_eff @ omega + g.T @ (j * (rel + g @ omega))
        motor = k * cur - b * rel  # torque on each rotor
        d_omega = np.linalg.solve(inertia_eff, -np.cross(omega, h_total) - g.T @ motor)
        d_rel = motor / j - g @ d_omega
        d_cur = (voltage - k * rel - r * cur) / lh
        return np.concatenate([d_omega, d_rel, d_cur])

    x0 = np.concatenate([omega0, np.zeros(2 * m)])
    t_eval = np.arange(1, round(t_end / 0.1) + 1) * 0.1
    sol = solve_ivp(rhs, (0, t_end), x0, method="Radau", rtol=1e-11, atol=1e-14, t_eval=t_eval)
    return sol.y.T


def test_stiff_motor_block_is_stable_and_accurate_at_the_default_step(deployer):
    """dt = 0.1 s is 50 electrical time constants (L/R = 2 ms): plain RK4 would diverge there."""
    assert deployer.simulation.dt / (
        deployer.wheels.inductance / deployer.wheels.resistance
    ) == pytest.approx(50)
    plant = nominal_plant(deployer)
    omega0 = np.array([1e-3, -2e-3, 5e-4])
    state = initial_state(plant, torch.tensor(omega0, dtype=F64))
    action = torch.zeros(plant.action_size, dtype=F64)
    action[6:10] = torch.tensor([1.0, -1.0, 0.5, 0.8])
    _, samples, _ = run_slot(plant, state, action, 100, 1)  # 10 s, sampled every step
    ref = reference_wheel_ode(
        deployer,
        deployer.configuration(0).massprops.inertia,
        action[6:10].numpy() * 28.0,
        omega0,
        10.0,
    )
    ours = torch.cat([samples.omega[0], samples.wheel_speed[0], samples.wheel_current[0]], -1).numpy()
    scale = np.abs(ref).max(0)
    err = np.abs(ours - ref).max(0) / scale
    assert err.max() < 1e-8, err  # measured: about 2e-9 at worst
    # why the block is solved exactly: explicit RK4's amplification at z = -R/L dt = -50
    z = -50.0
    assert abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) > 1e5
    assert np.abs(samples.wheel_current.numpy()).max() <= 28.0 / 4.0  # bounded by V/R: no blow-up


def test_step_reports_usage(deployer):
    plant = nominal_plant(deployer)
    state = initial_state(plant, torch.zeros(3, dtype=F64))
    action = torch.zeros(plant.action_size, dtype=F64)
    action[1] = 0.5
    action[6] = 1.0
    _, used = step(plant, state, action, 0.0)
    assert used.thruster_opening[0, 1] > 0 and used.thruster_opening[0, [0, 2, 3, 4, 5]].abs().max() == 0
    assert used.wheel_power[0, 0] > 0 and used.wheel_power[0, 1:].abs().max() == 0
    with pytest.raises(ValueError, match="dt must be in"):
        nominal_plant(deployer, dt=math.inf)
