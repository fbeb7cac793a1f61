"""The normalised action vector and its layout: ``[thrusters | wheels | magnetorquers]``.

Every actuation in the project, an environment's action, a sequence file's slot, a baseline's
candidate, is one vector of ``A = N + M + 3`` numbers in this order:

    thrusters      N duties in [0, 1]                      (PWM duty of each thruster)
    wheels         M voltages in [-1, 1], times the supply voltage
    magnetorquers  3 dipoles in [-1, 1], times the maximum dipole (body x, y, z rods)

``ActionLayout`` holds the groups' names, slices and bounds; ``thruster_about`` finds a thruster by the
torque it makes, so that no caller hard-codes which index is "pitch".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class ActionLayout:
    """Names, slices and bounds of the groups of a manifest's normalised action."""

    n_thrusters: int
    n_wheels: int
    n_magnetorquers: int = 3

    @classmethod
    def of(cls, manifest) -> ActionLayout:
        return cls(manifest.n_thrusters, manifest.n_wheels)

    @property
    def size(self) -> int:
        return self.n_thrusters + self.n_wheels + self.n_magnetorquers

    @property
    def thrusters(self) -> slice:
        return slice(0, self.n_thrusters)

    @property
    def wheels(self) -> slice:
        return slice(self.n_thrusters, self.n_thrusters + self.n_wheels)

    @property
    def magnetorquers(self) -> slice:
        return slice(self.n_thrusters + self.n_wheels, self.size)

    def groups(self) -> dict[str, tuple[slice, float, float]]:
        """group name -> (slice, low, high), in action order; the names are the sequence file's fields."""
        return {
            "thrusters": (self.thrusters, 0.0, 1.0),
            "wheels": (self.wheels, -1.0, 1.0),
            "magnetorquers": (self.magnetorquers, -1.0, 1.0),
        }

    def bounds(self, dtype=torch.float64, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Low and high (A,): thruster duties [0, 1], wheels and rods [-1, 1]."""
        low = torch.empty(self.size, dtype=dtype, device=device)
        high = torch.empty(self.size, dtype=dtype, device=device)
        for part, lo, hi in self.groups().values():
            low[part], high[part] = lo, hi
        return low, high

    def split(self, action):
        """(thruster duties (*S, N), wheel commands (*S, M), rod commands (*S, 3)) of (*S, A), as views."""
        return action[..., self.thrusters], action[..., self.wheels], action[..., self.magnetorquers]


def thruster_about(manifest, direction: str) -> int:
    """Index of the thruster whose full-output torque points most along ``direction``, one of
    ``+x -x +y -y +z -z`` (body axes: x roll, y pitch, z yaw for the shipped deployers)."""
    if len(direction) != 2 or direction[0] not in "+-" or direction[1] not in AXES:
        raise ValueError(f"direction must be one of +x, -x, +y, -y, +z, -z, got {direction!r}")
    unit = np.zeros(3)
    unit[AXES.index(direction[1])] = 1.0 if direction[0] == "+" else -1.0
    # (3, N) N m; thrusters given by position: about the first configuration's centre of mass
    torque = manifest.thrusters.torque_about(manifest.configurations[0].massprops.com)
    cosine = (unit @ torque) / np.maximum(np.linalg.norm(torque, axis=0), 1e-300)
    return int(np.argmax(cosine))
