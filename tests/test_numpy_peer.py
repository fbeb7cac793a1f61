"""The numpy peer (eval.bench.numpy_sim) integrates the same model: it matches vecsim to round-off."""

import numpy as np
import pytest
import torch

from eval.bench.numpy_sim import NumpySpacecraft
from vecsim.physics.dynamics import Plant, initial_state, wheel_speed
from vecsim.physics.noise import Realisation, draw_realisation
from vecsim.physics.rollout import run_slot


@pytest.mark.parametrize("fused", [False, True], ids=["eager", "fused"])
def test_numpy_peer_matches_torch_simulator(deployer, fused):
    """Both the eager and the compiled (fused) step of vecsim agree with the peer to 1e-9."""
    g = torch.Generator().manual_seed(9)
    realisation = draw_realisation(deployer, (3,), g)
    plant = Plant.of_configurations(deployer, deployer.configurations, realisation, (3,), axis=0)
    state = initial_state(plant, realisation.omega0)
    actions = np.array(
        [
            [0, 0.8, 0, 0, 0, 0.3, 1, -0.4, 0, 0.7, 1, 0, -1],
            [0.45, 0, 0, 0, 1, 0, 0, 0, -1, 0, 0, 1, 0],
        ]
    )
    torch_rates = []
    for action in actions:
        state, samples, _ = run_slot(plant, state, torch.as_tensor(action), 50, 1, fused=fused)
        torch_rates.append(samples.omega)
    torch_rates = torch.cat(torch_rates, dim=-2).numpy()
    for b in range(3):
        r = Realisation(**{k: v[b] for k, v in vars(realisation).items()})
        craft = NumpySpacecraft(
            deployer,
            plant.inertia[b].numpy(),
            r.thruster_scale.numpy(),
            r.wheel_voltage_scale.numpy(),
            r.dipole_scale.numpy(),
            r.disturbance_torque.numpy(),
        )
        craft.reset(r.omega0.numpy())
        rates = np.concatenate([craft.run_slot(a, 50)[0] for a in actions])
        assert np.abs(rates - torch_rates[b]).max() < 1e-9 * np.abs(torch_rates[b]).max()
        speed = wheel_speed(plant, state)[b].numpy()
        assert np.abs(speed).min() > 1.0  # the wheels were driven
        assert np.abs(craft.wheel_speed() - speed).max() < 1e-9 * np.abs(speed).max()
