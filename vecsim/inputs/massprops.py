"""Mass properties of a bus with payloads: composite centre of mass and inertia (paper Eqs. 4-6).

Bodies are uniform boxes, uniform solid cylinders or point masses, each placed in the spacecraft's
structural frame (metres, axes fixed to the bus). ``composite`` returns the total mass, the composite
centre of mass and the inertia tensor about it: every body's own inertia, rotated into the structural
axes, is moved to the composite centre of mass by the parallel-axis (Steiner) theorem,
``I~ = I + m [(R . R) 1 - R (x) R]`` (paper Eq. 6, where the paper's bracket carries the mass).

Everything here is plain float64 numpy: mass properties are computed once per configuration and
handed to the simulator as tensors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Relative tolerances for the physical checks (float64 round-off on inertia values near 1e5).
_SYMMETRY_RTOL = 1e-9
_TRIANGLE_RTOL = 1e-9


class PhysicsError(ValueError):
    """A body or a composite that is not a physical rigid body; the message names it."""


def _vector3(name: str, what: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise PhysicsError(f"{name}: {what} must be 3 finite numbers, got {value!r}")
    return v


def _positive(name: str, what: str, value) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise PhysicsError(f"{name}: {what} must be > 0, got {v!r}")
    return v


def check_inertia(name: str, inertia: np.ndarray) -> np.ndarray:
    """Return ``inertia`` (3, 3) kg m^2 if it is a rigid body's, else raise PhysicsError naming ``name``.

    A rigid body's inertia tensor is symmetric, positive definite, and its principal moments obey
    the triangle inequality ``I1 + I2 >= I3`` for every ordering (equality: a flat lamina or a rod).
    """
    inertia = np.asarray(inertia, dtype=np.float64)
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise PhysicsError(f"{name}: inertia must be a finite 3x3 matrix, got {inertia.tolist()!r}")
    scale = np.abs(inertia).max()
    asym = np.abs(inertia - inertia.T).max()
    if asym > _SYMMETRY_RTOL * scale:
        raise PhysicsError(
            f"{name}: inertia is not symmetric (largest |I - I^T| = {asym:.3g} kg m^2): {inertia.tolist()!r}"
        )
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if moments[0] <= 0.0:
        raise PhysicsError(
            f"{name}: inertia is not positive definite (principal moments {moments.tolist()!r} kg m^2)"
        )
    if moments[0] + moments[1] < moments[2] * (1.0 - _TRIANGLE_RTOL):
        raise PhysicsError(
            f"{name}: principal moments {moments.tolist()!r} kg m^2 break the triangle inequality "
            f"I1 + I2 >= I3 ({moments[0] + moments[1]:.6g} < {moments[2]:.6g})"
        )
    return inertia


def _rotation(name: str, rotation) -> np.ndarray:
    """A proper rotation matrix (3, 3) mapping body axes to structural axes (identity if None)."""
    if rotation is None:
        return np.eye(3)
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise PhysicsError(
            f"{name}: rotation must be a finite 3x3 matrix, got {np.asarray(rotation).tolist()!r}"
        )
    if np.abs(r @ r.T - np.eye(3)).max() > 1e-9 or np.linalg.det(r) < 0.0:
        raise PhysicsError(f"{name}: rotation is not a proper orthonormal matrix: {r.tolist()!r}")
    return r


@dataclass(frozen=True)
class Box:
    """Uniform solid box: ``mass`` kg, edge lengths ``size`` (3,) m along its own axes, centre at
    ``position`` (3,) m; ``rotation`` (3, 3) maps the box's axes to the structural axes."""

    mass: float
    size: tuple
    position: tuple
    rotation: object = None
    name: str = "box"

    def inertia_about_own_cm(self) -> np.ndarray:
        """(3, 3) kg m^2 about the box's centre, in structural axes."""
        a, b, c = self.size
        local = self.mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        r = _rotation(self.name, self.rotation)
        return r @ local @ r.T

    def validate(self) -> None:
        _positive(self.name, "mass", self.mass)
        size = _vector3(self.name, "size", self.size)
        for axis, length in zip("xyz", size):
            _positive(self.name, f"size along {axis}", length)
        _vector3(self.name, "position", self.position)
        _rotation(self.name, self.rotation)


@dataclass(frozen=True)
class Cylinder:
    """Uniform solid cylinder: ``mass`` kg, ``radius`` and ``length`` m, symmetry ``axis`` (3,)
    (any non-zero vector, normalised here), centre at ``position`` (3,) m."""

    mass: float
    radius: float
    length: float
    axis: tuple
    position: tuple
    name: str = "cylinder"

    def inertia_about_own_cm(self) -> np.ndarray:
        """(3, 3) kg m^2 about the cylinder's centre, in structural axes."""
        axis = np.asarray(self.axis, dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        axial = 0.5 * self.mass * self.radius**2
        transverse = self.mass * (3.0 * self.radius**2 + self.length**2) / 12.0
        return transverse * np.eye(3) + (axial - transverse) * np.outer(axis, axis)

    def validate(self) -> None:
        _positive(self.name, "mass", self.mass)
        _positive(self.name, "radius", self.radius)
        _positive(self.name, "length", self.length)
        axis = _vector3(self.name, "axis", self.axis)
        if np.linalg.norm(axis) == 0.0:
            raise PhysicsError(f"{self.name}: axis must be a non-zero vector, got {self.axis!r}")
        _vector3(self.name, "position", self.position)


@dataclass(frozen=True)
class PointMass:
    """A point mass of ``mass`` kg at ``position`` (3,) m (no inertia about its own centre)."""

    mass: float
    position: tuple
    name: str = "point"

    def inertia_about_own_cm(self) -> np.ndarray:
        return np.zeros((3, 3))

    def validate(self) -> None:
        _positive(self.name, "mass", self.mass)
        _vector3(self.name, "position", self.position)


Body = Box | Cylinder | PointMass


@dataclass(frozen=True)
class MassProperties:
    """Composite mass properties: ``mass`` kg, ``com`` (3,) m in structural axes, ``inertia`` (3, 3)
    kg m^2 about ``com`` in structural axes."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def parallel_axis(inertia_cm: np.ndarray, mass: float, offset: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) about a point at ``offset`` (3,) m from the body's centre of mass (paper Eq. 6)."""
    offset = np.asarray(offset, dtype=np.float64)
    return inertia_cm + mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))


def composite(bodies, name: str = "composite") -> MassProperties:
    """Mass, centre of mass (paper Eq. 4) and inertia about it (Eqs. 5-6) of rigidly joined ``bodies``.

    Each body is validated first, and the result is checked to be a physical rigid body; a
    PhysicsError names the offending body (or ``name`` for the composite).
    """
    bodies = list(bodies)
    if not bodies:
        raise PhysicsError(f"{name}: needs at least one body")
    for body in bodies:
        body.validate()
        if not isinstance(body, PointMass):
            check_inertia(body.name, body.inertia_about_own_cm())
    masses = np.array([float(b.mass) for b in bodies])
    positions = np.array([np.asarray(b.position, dtype=np.float64) for b in bodies])
    total = masses.sum()
    com = (masses[:, None] * positions).sum(axis=0) / total
    inertia = np.zeros((3, 3))
    for body, mass, position in zip(bodies, masses, positions):
        inertia += parallel_axis(body.inertia_about_own_cm(), mass, position - com)
    inertia = 0.5 * (inertia + inertia.T)  # remove round-off asymmetry
    check_inertia(name, inertia)
    return MassProperties(mass=float(total), com=com, inertia=inertia)


@dataclass(frozen=True)
class Configuration:
    """One candidate configuration: which payloads are still aboard, and its mass properties."""

    stage: int
    name: str
    aboard: tuple
    deployed: tuple
    massprops: MassProperties = field(repr=False)


def describe(aboard, deployed) -> str:
    """Human name of a configuration, e.g. ``"P1 deployed, P2 aboard"``."""
    parts = [f"{p} deployed" for p in deployed] + [f"{p} aboard" for p in aboard]
    return ", ".join(parts) if parts else "bus only"


def deployment_configurations(bus: Body, payloads: dict, order) -> list[Configuration]:
    """Configurations 0..N of deploying ``payloads`` (name -> body) one by one in ``order``.

    Stage k has the first k payloads of ``order`` released and the rest aboard; stage 0 is the full
    stack. Payloads not named in ``order`` stay aboard throughout.
    """
    order = list(order)
    unknown = [p for p in order if p not in payloads]
    if unknown:
        raise PhysicsError(f"deployment order names unknown payload(s) {unknown!r}")
    if len(set(order)) != len(order):
        raise PhysicsError(f"deployment order repeats a payload: {order!r}")
    configs = []
    for stage in range(len(order) + 1):
        deployed = tuple(order[:stage])
        aboard = tuple(p for p in payloads if p not in deployed)
        configs.append(configuration(bus, payloads, aboard, stage=stage))
    return configs


def configuration(bus: Body, payloads: dict, aboard, stage: int = 0, name: str = "") -> Configuration:
    """The configuration with exactly the payloads ``aboard`` (names) attached to ``bus``."""
    aboard = tuple(aboard)
    twice = sorted({p for p in aboard if aboard.count(p) > 1})
    if twice:
        raise PhysicsError(f"configuration {name or list(aboard)} names payload(s) {twice} twice")
    unknown = [p for p in aboard if p not in payloads]
    if unknown:
        raise PhysicsError(f"configuration names unknown payload(s) {unknown!r}")
    deployed = tuple(p for p in payloads if p not in aboard)
    label = name or describe(aboard, deployed)
    props = composite([bus] + [payloads[p] for p in aboard], name=f"configuration '{label}'")
    return Configuration(stage=stage, name=label, aboard=aboard, deployed=deployed, massprops=props)
