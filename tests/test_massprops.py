"""Mass properties (paper Eqs. 4-6) against independent point-cloud sums, and rejection of bad bodies."""

import numpy as np
import pytest

from vecsim.inputs.massprops import (
    Box,
    Cylinder,
    PhysicsError,
    PointMass,
    check_inertia,
    composite,
    deployment_configurations,
)


def rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box_cloud(box, n=40):
    """Cell-centre points of a box (each of equal mass), rotated and placed as the box is."""
    axes = [(np.arange(n) + 0.5) / n - 0.5 for _ in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) * np.asarray(box.size)
    rot = np.eye(3) if box.rotation is None else np.asarray(box.rotation)
    points = grid @ rot.T + np.asarray(box.position)
    return points, np.full(len(points), box.mass / len(points))


def cylinder_cloud(cyl, n=60):
    """Quadrature points of a solid cylinder along x: radial midpoints weighted by r dr."""
    r = (np.arange(n) + 0.5) / n * cyl.radius
    theta = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    x = ((np.arange(n) + 0.5) / n - 0.5) * cyl.length
    rr, tt, xx = np.meshgrid(r, theta, x, indexing="ij")
    weight = np.broadcast_to(rr, rr.shape).ravel()
    points = np.stack([xx.ravel(), (rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel()], -1)
    return points + np.asarray(cyl.position), cyl.mass * weight / weight.sum()


def cloud_properties(points, masses):
    com = (masses[:, None] * points).sum(0) / masses.sum()
    d = points - com
    inertia = np.einsum(
        "n,nij->ij",
        masses,
        (d * d).sum(1)[:, None, None] * np.eye(3) - d[:, :, None] * d[:, None, :],
    )
    return masses.sum(), com, inertia


def test_composite_matches_point_cloud():
    bodies = [
        Cylinder(
            mass=1000.0,
            radius=0.9,
            length=4.0,
            axis=(1, 0, 0),
            position=(0.0, 0.1, -0.2),
            name="bus",
        ),
        Box(
            mass=80.0,
            size=(1.2, 0.6, 0.4),
            position=(2.6, 0.5, 0.3),
            rotation=rotation_z(0.4),
            name="P1",
        ),
        PointMass(mass=15.0, position=(-1.0, -0.7, 0.8), name="ballast"),
    ]
    clouds = [
        box_cloud(bodies[1]),
        cylinder_cloud(bodies[0]),
        (np.array([bodies[2].position]), np.array([15.0])),
    ]
    points = np.concatenate([c[0] for c in clouds])
    masses = np.concatenate([c[1] for c in clouds])
    mass, com, inertia = cloud_properties(points, masses)
    props = composite(bodies)
    assert props.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(props.com, com, rtol=0, atol=1e-12)
    # midpoint quadrature under-estimates second moments by O(1/n^2) (1/40^2 = 6e-4)
    np.testing.assert_allclose(props.inertia, inertia, rtol=0, atol=1e-3 * np.abs(inertia).max())


def test_single_box_closed_form_and_parallel_axis():
    box = Box(mass=12.0, size=(1.0, 2.0, 3.0), position=(0.0, 0.0, 0.0))
    np.testing.assert_allclose(np.diag(box.inertia_about_own_cm()), [13.0, 10.0, 5.0])
    # a box and a point mass: inertia about the shared CM by hand
    props = composite([box, PointMass(mass=4.0, position=(2.0, 0.0, 0.0))])
    np.testing.assert_allclose(props.com, [0.5, 0.0, 0.0])
    expected = box.inertia_about_own_cm() + np.diag([0.0, 12 * 0.25 + 4 * 2.25, 12 * 0.25 + 4 * 2.25])
    np.testing.assert_allclose(props.inertia, expected)


def test_deployment_configurations(deployer):
    configs = deployer.configurations
    assert [c.stage for c in configs] == [0, 1, 2]
    assert [c.name for c in configs] == [
        "P1 aboard, P2 aboard",
        "P1 deployed, P2 aboard",
        "P1 deployed, P2 deployed",
    ]
    assert [c.massprops.mass for c in configs] == [10400.0, 10200.0, 10000.0]
    # the last stage is the bare bus: a solid cylinder about its own centre
    bus = 10000.0
    np.testing.assert_allclose(
        np.diag(configs[2].massprops.inertia),
        [0.5 * bus * 1.83**2] + [bus * (3 * 1.83**2 + 81) / 12] * 2,
    )


@pytest.mark.parametrize(
    "body, match",
    [
        (
            Box(mass=-5.0, size=(1, 1, 1), position=(0, 0, 0), name="P7"),
            r"P7: mass must be > 0, got -5.0",
        ),
        (
            Box(mass=5.0, size=(1, 0, 1), position=(0, 0, 0), name="P7"),
            r"P7: size along y must be > 0",
        ),
        (
            Cylinder(mass=5.0, radius=-1, length=1, axis=(1, 0, 0), position=(0, 0, 0), name="bus"),
            r"bus: radius",
        ),
        (
            Cylinder(mass=5.0, radius=1, length=1, axis=(0, 0, 0), position=(0, 0, 0), name="bus"),
            r"bus: axis",
        ),
        (PointMass(mass=float("nan"), position=(0, 0, 0), name="pm"), r"pm: mass"),
        (
            Box(
                mass=5.0,
                size=(1, 1, 1),
                position=(0, 0, 0),
                rotation=np.diag([1.0, 1.0, -1.0]),
                name="P3",
            ),
            r"P3: rotation",
        ),
    ],
)
def test_bad_bodies_are_named(body, match):
    with pytest.raises(PhysicsError, match=match):
        composite([body])


@pytest.mark.parametrize(
    "inertia, match",
    [
        (np.array([[10.0, 1.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]), "not symmetric"),
        (np.diag([10.0, -1.0, 10.0]), "not positive definite"),
        (np.diag([1.0, 1.0, 5.0]), "triangle inequality"),
    ],
)
def test_non_physical_inertia_rejected(inertia, match):
    with pytest.raises(PhysicsError, match=f"tank: .*{match}"):
        check_inertia("tank", inertia)


def test_composite_needs_bodies_and_known_payloads():
    with pytest.raises(PhysicsError, match="at least one body"):
        composite([])
    bus = PointMass(mass=1.0, position=(0, 0, 0), name="bus")
    with pytest.raises(PhysicsError, match=r"unknown payload\(s\) \['P9'\]"):
        deployment_configurations(bus, {"P1": PointMass(1.0, (1, 0, 0), "P1")}, ["P9"])
