"""A spacecraft as built: its hardware, drawn once and kept through every configuration.

A real deployer never matches its manifest. ``draw_spacecraft`` draws, for each of a batch of
spacecraft, what its hardware is: the actuators' output errors of the manifest's ``[noise]``
section (thruster force scale, wheel voltage scale, rod dipole scale), and, scaled by
``uncertainty``, the deviations of its ``[uncertainty]`` section (``vecsim.inputs.manifest.
Uncertainty``): the bus's own central inertia and centre of mass, each thruster's tilt (and
position), the gyro's scale factor and misalignment, each wheel's spin axis. A spacecraft keeps
them through its configurations, so that its recordings before and after a release share its
hardware, as a real transition's do; what changes from one recording to the next (the
disturbance torque, the initial rate, the gyro bias, the white noise) is drawn per recording by
``vecsim.physics.noise``. Every identification method keeps assuming the manifest.

``plant_as_built`` gives the plant of spacecraft in one configuration: the composite inertia and
centre of mass with the bus's errors (paper Eqs. 4-6), the thrusters' torques tilted (couples) or
taken from the tilted forces at their moved positions about the moved centre of mass (thrusters
by position), the wheels' axes turned. ``gyro_reading`` applies the gyro's scale and
misalignment. Draws come from a seeded CPU generator in float64, as ``vecsim.physics.noise``'s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from vecsim.inputs.limits import UNCERTAINTY_LIMIT
from vecsim.inputs.manifest import Manifest
from vecsim.inputs.massprops import Configuration
from vecsim.physics.dynamics import Plant, cross, matvec
from vecsim.physics.noise import Realisation


@dataclass(frozen=True)
class Spacecraft:
    """The hardware of a batch of spacecraft; leading shape ``*S`` is the batch.

    thruster_scale (*S, N), wheel_voltage_scale (*S, M), dipole_scale (*S, 3): output factors (1 =
    nominal); bus_inertia_error (*S, 3, 3) kg m^2, symmetric, added to the bus's central inertia;
    bus_com_offset (*S, 3) m; thruster_rotation (*S, N, 3) rad, a rotation vector per thruster
    (of its torque for couples, of its force for thrusters by position); thruster_position_offset
    (*S, N, 3) m; gyro_error (*S, 3, 3): the gyro reads (E + gyro_error) omega; wheel_rotation
    (*S, M, 3) rad, a rotation vector per wheel axis.
    """

    thruster_scale: torch.Tensor
    wheel_voltage_scale: torch.Tensor
    dipole_scale: torch.Tensor
    bus_inertia_error: torch.Tensor
    bus_com_offset: torch.Tensor
    thruster_rotation: torch.Tensor
    thruster_position_offset: torch.Tensor
    gyro_error: torch.Tensor
    wheel_rotation: torch.Tensor


def check_uncertainty(manifest: Manifest, uncertainty: float) -> None:
    """Refuse (ValueError, naming the flag and the field) a multiplier that is not finite and >= 0,
    or that takes a sigma of the manifest's ``[uncertainty]`` past ``UNCERTAINTY_LIMIT``."""
    if not 0.0 <= uncertainty < float("inf"):
        raise ValueError(f"--uncertainty must be a finite number >= 0, got {uncertainty!r}")
    for field in dataclasses.fields(manifest.uncertainty):
        sigma = getattr(manifest.uncertainty, field.name)
        if uncertainty * sigma > UNCERTAINTY_LIMIT:
            raise ValueError(
                f"--uncertainty {uncertainty:g} times uncertainty.{field.name} {sigma:g} of {manifest.name} "
                f"is {uncertainty * sigma:g}, above {UNCERTAINTY_LIMIT}: no longer a small deviation"
            )


def bus_inertia_sigma(manifest: Manifest) -> np.ndarray:
    """(3, 3) kg m^2: the 1-sigma of each entry of the bus's central inertia error at the
    ``[uncertainty]`` section's level: each moment's relative sigma times it, each product's
    relative sigma times the geometric mean of its two moments."""
    known, moments = manifest.uncertainty, manifest.bus.inertia.diagonal()
    relative = np.full((3, 3), known.bus_product_sigma)
    np.fill_diagonal(relative, known.bus_inertia_sigma)
    return relative * np.sqrt(np.outer(moments, moments))


def draw_spacecraft(
    manifest: Manifest, count: int, seed: int, uncertainty: float = 1.0, *, dtype=torch.float64, device=None
) -> Spacecraft:
    """The hardware of ``count`` spacecraft from ``seed``: the ``[noise]`` section's output errors
    at their sigmas, the ``[uncertainty]`` section's at theirs times ``uncertainty`` (0: the
    manifest exact but for the output errors). The same seed gives the same spacecraft whatever
    ``uncertainty`` is: only the deviations' sizes change."""
    check_uncertainty(manifest, uncertainty)
    generator = torch.Generator().manual_seed(seed)
    noise, known = manifest.noise, manifest.uncertainty
    n, m = manifest.n_thrusters, manifest.n_wheels

    def normal(*shape):
        return torch.randn((count, *shape), generator=generator, dtype=torch.float64)

    scales = {
        "thruster_scale": 1.0 + noise.thruster_scale_sigma * normal(n),
        "wheel_voltage_scale": 1.0 + noise.wheel_voltage_sigma * normal(m),
        "dipole_scale": 1.0 + noise.dipole_sigma * normal(3),
    }
    upper = torch.triu(normal(3, 3), diagonal=1)
    unit = torch.diag_embed(normal(3)) + upper + upper.transpose(-1, -2)  # symmetric, standard normal
    by_position = manifest.thrusters.torque is None
    deviations = {
        "bus_inertia_error": uncertainty * unit * torch.as_tensor(bus_inertia_sigma(manifest)),
        "bus_com_offset": uncertainty * known.bus_com_sigma * normal(3),
        "thruster_rotation": uncertainty * known.thruster_tilt_sigma * normal(n, 3),
        "thruster_position_offset": uncertainty * known.thruster_position_sigma * normal(n, 3) * by_position,
        "gyro_error": uncertainty * gyro_error(
            normal(3, 3), known.gyro_scale_sigma, known.gyro_misalignment_sigma
        ),
        "wheel_rotation": uncertainty * known.wheel_axis_sigma * normal(m, 3),
    }  # fmt: skip
    draws = {**scales, **deviations}
    return Spacecraft(**{k: v.to(dtype=dtype, device=device) for k, v in draws.items()})


def exact_spacecraft(manifest: Manifest, shape: tuple, realisation: Realisation) -> Spacecraft:
    """Spacecraft of batch ``shape`` built as the manifest says, with ``realisation``'s output
    errors: the point that ``vecsim.identification.likelihood`` moves one deviation at a time."""
    like = dict(dtype=realisation.omega0.dtype, device=realisation.omega0.device)
    n, m = manifest.n_thrusters, manifest.n_wheels
    zeros = {"bus_inertia_error": (3, 3), "bus_com_offset": (3,), "thruster_rotation": (n, 3),
             "thruster_position_offset": (n, 3), "gyro_error": (3, 3), "wheel_rotation": (m, 3)}  # fmt: skip
    kept = {
        k: getattr(realisation, k).clone() for k in ("thruster_scale", "wheel_voltage_scale", "dipole_scale")
    }
    return Spacecraft(**kept, **{k: torch.zeros(tuple(shape) + size, **like) for k, size in zeros.items()})


def gyro_error(unit: torch.Tensor, scale_sigma: float, misalignment_sigma: float) -> torch.Tensor:
    """(*S, 3, 3) from standard normal draws ``unit``: scale errors on the diagonal, misalignment
    off it."""
    eye = torch.eye(3, dtype=unit.dtype)
    return unit * (scale_sigma * eye + misalignment_sigma * (1.0 - eye))


def rotate(vectors: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """``vectors`` (*S, K, 3) turned by the rotation vectors ``rotation`` (*S, K, 3) rad
    (Rodrigues' formula, exact at any angle)."""
    angle = rotation.norm(dim=-1, keepdim=True)
    axis = torch.where(angle > 0, rotation / torch.where(angle > 0, angle, 1.0), 0.0)  # none: no turn
    along = (axis * vectors).sum(-1, keepdim=True) * axis
    cos, sin = torch.cos(angle), torch.sin(angle)
    return vectors * cos + cross(axis, vectors) * sin + along * (1.0 - cos)


def massprops_as_built(config: Configuration, manifest: Manifest, craft: Spacecraft) -> tuple:
    """The composite inertia (*S, 3, 3) kg m^2 about the composite centre of mass, and that
    centre (*S, 3) m, of ``config`` on spacecraft whose bus has ``craft``'s errors: the bus's
    central inertia plus its error, its centre of mass moved by its offset (paper Eqs. 4-6, taken
    through the inertia about the structural origin, so that the payloads need not be known)."""
    like = dict(dtype=craft.bus_com_offset.dtype, device=craft.bus_com_offset.device)
    total, bus = config.massprops, manifest.bus
    eye = torch.eye(3, **like)

    def point(mass, r):  # a point mass's inertia about the origin, (*S, 3, 3)
        return mass * ((r * r).sum(-1)[..., None, None] * eye - r[..., :, None] * r[..., None, :])

    com = torch.as_tensor(total.com, **like)
    bus_com = torch.as_tensor(bus.com, **like)
    moved = bus_com + craft.bus_com_offset
    about_origin = torch.as_tensor(total.inertia, **like) + point(total.mass, com)
    about_origin = about_origin + point(bus.mass, moved) - point(bus.mass, bus_com) + craft.bus_inertia_error
    new_com = com + (bus.mass / total.mass) * craft.bus_com_offset
    inertia = about_origin - point(total.mass, new_com)
    return 0.5 * (inertia + inertia.transpose(-1, -2)), new_com


def thrusters_as_built(manifest: Manifest, com: torch.Tensor, craft: Spacecraft) -> torch.Tensor:
    """Full-output thruster torques (*S, 3, N) N m: each couple's torque turned by its rotation,
    or each thruster's turned force at its moved position about the centre of mass ``com`` (*S, 3)."""
    thr, like = manifest.thrusters, dict(dtype=com.dtype, device=com.device)
    if thr.torque is not None:
        columns = torch.as_tensor(thr.torque.T, **like).expand_as(craft.thruster_rotation)
        return rotate(columns, craft.thruster_rotation).transpose(-1, -2)
    forces = torch.as_tensor(thr.forces, **like).expand_as(craft.thruster_rotation)
    forces = rotate(forces, craft.thruster_rotation)
    arms = torch.as_tensor(thr.positions, **like) + craft.thruster_position_offset - com[..., None, :]
    return cross(arms, forces).transpose(-1, -2)


def craft_at(craft: Spacecraft, axis: int, index: int) -> Spacecraft:
    """The spacecraft at ``index`` of batch axis ``axis``."""
    return Spacecraft(
        **{f.name: getattr(craft, f.name).select(axis, index) for f in dataclasses.fields(craft)}
    )


def plant_as_built(
    manifest: Manifest, configurations, craft: Spacecraft, realisation: Realisation, axis: int = 0
) -> Plant:
    """The plant of ``craft``'s spacecraft (batch *S) whose batch axis ``axis`` runs over
    ``configurations`` (one may stand for every index of it, as in ``Plant.of_configurations``),
    with ``realisation``'s per-recording draws and ``craft``'s output errors in place of its own."""
    if axis < 0:
        raise ValueError(f"axis must count from the front of the batch shape, got {axis}")
    if len(configurations) == 1:
        inertia, com = massprops_as_built(configurations[0], manifest, craft)
    else:
        parts = [
            massprops_as_built(c, manifest, craft_at(craft, axis, k)) for k, c in enumerate(configurations)
        ]
        inertia, com = (torch.stack([p[part] for p in parts], dim=axis) for part in (0, 1))
    like = dict(dtype=inertia.dtype, device=inertia.device)
    axes = torch.as_tensor(manifest.wheels.axes, **like).expand_as(craft.wheel_rotation)
    kept = {k: getattr(craft, k) for k in ("thruster_scale", "wheel_voltage_scale", "dipole_scale")}
    return Plant.build(
        manifest, inertia, dataclasses.replace(realisation, **kept), com=com,
        thruster_matrix=thrusters_as_built(manifest, com, craft),
        wheel_axes=rotate(axes, craft.wheel_rotation),
    )  # fmt: skip


def gyro_reading(omega: torch.Tensor, craft: Spacecraft) -> torch.Tensor:
    """What the gyro's axes read of the body rates ``omega`` (*S, T, 3): (E + gyro_error) omega."""
    return omega + matvec(craft.gyro_error[..., None, :, :], omega)
