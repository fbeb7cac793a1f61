"""Deployer manifests: TOML files describing the bus, payloads, deployment, actuators, sensors and noise.

The schema, with units and defaults, is in ``docs/MODEL.md``. ``load_manifest`` checks every key:
an unknown key, a missing required key, a value of the wrong type or a non-physical body is a
``ManifestError`` whose message names the file and the dotted key, e.g. ``payloads.P1.mass``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from vecsim.inputs.files import as_number, check_table, content_digest, read_toml
from vecsim.inputs.limits import MAX_MAGNITUDE, MAX_SLOT_STEPS, MAX_SLOTS, UNCERTAINTY_LIMIT
from vecsim.inputs.massprops import (
    Box,
    Configuration,
    Cylinder,
    MassProperties,
    PhysicsError,
    PointMass,
    composite,
    configuration,
    deployment_configurations,
)


class ManifestError(ValueError):
    """A manifest that cannot be used; the message names the file and the key."""


REQUIRED = object()  # marks a required key in the schemas below

# section -> {key: (kind, default)}; kinds: "float", "int", "vector3", "matrix", "str", "strings".
SCHEMA = {
    "simulation": {
        "dt": ("float", 0.1),
        "slot_duration": ("float", 5.0),
        "max_slots": ("int", 10),
        "rate_limit": ("float", math.radians(5.0)),
    },
    "thrusters": {
        "torque": ("matrix", None),  # or positions and forces (Thrusters)
        "positions": ("matrix", None),
        "forces": ("matrix", None),
        "pwm_frequency": ("float", 2.0),
        "valve_time_constant": ("float", 0.02),
        "min_on_time": ("float", 0.02),
    },
    "wheels": {
        "axes": ("matrix", REQUIRED),
        "rotor_inertia": ("float", REQUIRED),
        "motor_constant": ("float", REQUIRED),
        "resistance": ("float", REQUIRED),
        "inductance": ("float", REQUIRED),
        "friction": ("float", REQUIRED),
        "supply_voltage": ("float", REQUIRED),
    },
    "magnetorquers": {
        "max_dipole": ("float", REQUIRED),
        "field_inertial": ("vector3", REQUIRED),
    },
    "gyro": {
        "noise_sigma": ("float", REQUIRED),
        "bias_sigma": ("float", 0.0),
        "rate_hz": ("float", 10.0),
    },
    "noise": {
        "thruster_scale_sigma": ("float", 0.0),
        "wheel_voltage_sigma": ("float", 0.0),
        "dipole_sigma": ("float", 0.0),
        "disturbance_torque_sigma": ("float", 0.0),
        "omega0_sigma": ("float", 0.0),
    },
    # What the identification does not know (Uncertainty): a reference level, 1 sigma, with
    # its sources in the class's docstring and docs/MODEL.md
    "uncertainty": {
        "bus_inertia_sigma": ("float", 0.01),
        "bus_product_sigma": ("float", 0.005),
        "bus_com_sigma": ("float", 0.01),
        "thruster_tilt_sigma": ("float", math.radians(0.25)),
        "thruster_position_sigma": ("float", 0.005),
        "gyro_scale_sigma": ("float", 1.0e-4),
        "gyro_misalignment_sigma": ("float", 1.0e-4),
        "wheel_axis_sigma": ("float", math.radians(0.1)),
    },
}
BODY_SCHEMA = {
    "box": {"mass": "float", "size": "vector3", "position": "vector3", "rotation": "matrix"},
    "cylinder": {
        "mass": "float",
        "radius": "float",
        "length": "float",
        "axis": "vector3",
        "position": "vector3",
    },
    "point": {"mass": "float", "position": "vector3"},
}
BODY_OPTIONAL = {"rotation"}
TOP_LEVEL = {"name", "description", "bus", "payloads", "deployment", *SCHEMA}
OPTIONAL_SECTIONS = {"noise", "simulation", "uncertainty"}


@dataclass(frozen=True)
class Thrusters:
    """The thrusters, given one of two ways: ``torque`` (3, N) N m of each at full output (pure
    couples, the same about any centre of mass: paper Eq. 7), or each thruster's nozzle
    ``positions`` (N, 3) m and full-output ``forces`` (N, 3) N in structural axes, whose torque is
    taken about the configuration's centre of mass (``torque_about``), so that a release, which
    moves the centre of mass, also changes what the thrusters do. The net force of single
    thrusters moves the centre of mass, which the attitude model leaves out. PWM at
    ``pwm_frequency`` Hz; first-order valve of ``valve_time_constant`` s; pulses shorter than
    ``min_on_time`` s are not fired."""

    torque: np.ndarray | None
    positions: np.ndarray | None
    forces: np.ndarray | None
    pwm_frequency: float
    valve_time_constant: float
    min_on_time: float

    @property
    def count(self) -> int:
        return self.torque.shape[1] if self.torque is not None else self.forces.shape[0]

    def torque_about(self, com) -> np.ndarray:
        """Full-output torques (3, N) N m about the centre of mass ``com`` (3,) m: ``torque``, or
        (position - com) x force."""
        if self.torque is not None:
            return self.torque
        if com is None:
            raise ValueError("thrusters given by position need a centre of mass to take their torque about")
        return np.cross(self.positions - np.asarray(com, dtype=float), self.forces).T


@dataclass(frozen=True)
class Wheels:
    """``axes`` (M, 3) unit spin axes; DC motor constants (paper Eqs. 9-10) in SI units."""

    axes: np.ndarray
    rotor_inertia: float
    motor_constant: float
    resistance: float
    inductance: float
    friction: float
    supply_voltage: float


@dataclass(frozen=True)
class Magnetorquers:
    """Three orthogonal rods of ``max_dipole`` A m^2 each; ``field_inertial`` (3,) T."""

    max_dipole: float
    field_inertial: np.ndarray


@dataclass(frozen=True)
class Gyro:
    """White noise ``noise_sigma`` rad/s per sample, constant bias drawn with ``bias_sigma`` rad/s
    per axis and realisation, sampled at ``rate_hz``."""

    noise_sigma: float
    bias_sigma: float
    rate_hz: float


@dataclass(frozen=True)
class Noise:
    """Per-realisation actuation errors and disturbances (1-sigma values).

    ``thruster_scale_sigma``, ``wheel_voltage_sigma``, ``dipole_sigma``: relative output errors;
    ``disturbance_torque_sigma``: N m per axis, constant over a run; ``omega0_sigma``: rad/s per
    axis of the unknown initial body rate.
    """

    thruster_scale_sigma: float
    wheel_voltage_sigma: float
    dipole_sigma: float
    disturbance_torque_sigma: float
    omega0_sigma: float


@dataclass(frozen=True)
class Uncertainty:
    """How well the hardware is known: 1-sigma deviations of the spacecraft as built from what the
    manifest says, which the simulator can draw as the truth (``vecsim.physics.hardware``, scaled by
    ``--uncertainty``) while every identification method keeps assuming the manifest. The defaults
    are a reference level:

    ``bus_inertia_sigma`` 0.01, relative error of each moment of the bus's own central inertia
    (oscillation rigs measure moments of inertia to better than 1%: SAWE paper 1013, "Error Terms
    for Moment of Inertia Measurement"); ``bus_product_sigma`` 0.005, error of each product of
    inertia relative to the geometric mean of its two moments (an estimate); ``bus_com_sigma`` 0.01 m
    per axis, the bus's centre of mass (an estimate, 1 cm); ``thruster_tilt_sigma`` 0.25 degree in
    rad, about each axis across the thrust (alignment after careful integration is tenths of a
    degree); ``thruster_position_sigma`` 0.005 m per axis, thrusters given by position only (an
    estimate); ``gyro_scale_sigma`` 1e-4, each axis's scale factor (100 ppm, LN-200 class FOG);
    ``gyro_misalignment_sigma`` 1e-4 rad, each off-diagonal term of the gyro's axes (an estimate);
    ``wheel_axis_sigma`` 0.1 degree in rad, about each axis across each wheel's spin axis (an
    estimate). The thrusters' force scale, the wheels' voltage and the rods' dipole errors are the
    ``[noise]`` section's, which the methods do know as priors.
    """

    bus_inertia_sigma: float
    bus_product_sigma: float
    bus_com_sigma: float
    thruster_tilt_sigma: float
    thruster_position_sigma: float
    gyro_scale_sigma: float
    gyro_misalignment_sigma: float
    wheel_axis_sigma: float


@dataclass(frozen=True)
class Simulation:
    """Integration step ``dt`` s, actuation slot length ``slot_duration`` s, at most ``max_slots``
    slots an episode, termination when any |omega| component exceeds ``rate_limit`` rad/s."""

    dt: float
    slot_duration: float
    max_slots: int
    rate_limit: float


@dataclass(frozen=True)
class Manifest:
    """A parsed, validated manifest. ``configurations`` are the candidate configurations."""

    name: str
    source: str
    configurations: tuple
    thrusters: Thrusters
    wheels: Wheels
    magnetorquers: Magnetorquers
    gyro: Gyro
    noise: Noise
    simulation: Simulation
    uncertainty: Uncertainty
    bus: MassProperties  # the bus alone, about its own centre of mass
    digest: str = ""  # of the tables it was parsed from (vecsim.inputs.files.content_digest)

    @property
    def n_thrusters(self) -> int:
        return self.thrusters.count

    @property
    def n_wheels(self) -> int:
        return self.wheels.axes.shape[0]

    def configuration(self, stage: int) -> Configuration:
        """The candidate configuration with index ``stage`` (0 = everything aboard)."""
        if not 0 <= stage < len(self.configurations):
            raise ManifestError(
                f"{self.source}: stage {stage} does not exist; valid stages are "
                f"0..{len(self.configurations) - 1} ({[c.name for c in self.configurations]})"
            )
        return self.configurations[stage]


def _coerce(source: str, key: str, kind: str, value):
    """Check one value against its kind; return it as float, int, str, list or ndarray."""
    where = f"{source}: {key}"
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ManifestError(f"{where} must be a number, got {value!r}")
        number = as_number(value)
        if number is None:
            raise ManifestError(
                f"{where} must be finite and at most {MAX_MAGNITUDE:g} in magnitude, got {value!r}"
            )
        return number
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ManifestError(f"{where} must be an integer, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ManifestError(f"{where} must be a string, got {value!r}")
        return value
    if kind == "strings":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ManifestError(f"{where} must be a list of names, got {value!r}")
        return value
    if kind == "matrix" and isinstance(value, list) and all(isinstance(row, list) for row in value):
        lengths = [len(row) for row in value]
        if len(set(lengths)) > 1:  # else numpy's error calls a ragged matrix non-numeric
            raise ManifestError(f"{where} rows must have one length, got rows of {lengths} numbers")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ManifestError(f"{where} must be numeric, got {value!r}") from None
    if kind == "vector3" and array.shape != (3,):
        raise ManifestError(f"{where} must be 3 numbers, got {value!r}")
    if kind == "matrix" and (array.ndim != 2 or array.size == 0):
        raise ManifestError(f"{where} must be a non-empty list of rows, got {value!r}")
    if not np.all(np.isfinite(array)) or np.abs(array).max() > MAX_MAGNITUDE:
        raise ManifestError(
            f"{where} must be finite and at most {MAX_MAGNITUDE:g} in magnitude, got {value!r}"
        )
    return array


def _section(source: str, name: str, table, schema: dict) -> dict:
    """Validate ``table`` against ``schema``: unknown keys and missing required keys name the key."""
    check_table(source, name, table, schema, ManifestError)
    out = {}
    for key, (kind, default) in schema.items():
        if key not in table:
            if default is REQUIRED:
                raise ManifestError(f"{source}: missing required key {name}.{key}")
            out[key] = default
        else:
            out[key] = _coerce(source, f"{name}.{key}", kind, table[key])
    return out


def _body(source: str, key: str, table) -> Box | Cylinder | PointMass:
    if not isinstance(table, dict):
        raise ManifestError(f"{source}: {key} must be a table, got {table!r}")
    shape = table.get("shape")
    if shape not in BODY_SCHEMA:
        raise ManifestError(f"{source}: {key}.shape must be one of {sorted(BODY_SCHEMA)}, got {shape!r}")
    schema = BODY_SCHEMA[shape]
    check_table(source, key, table, {"shape", *schema}, ManifestError)
    values = {}
    for field_name, kind in schema.items():
        if field_name not in table:
            if field_name in BODY_OPTIONAL:
                continue
            raise ManifestError(f"{source}: missing required key {key}.{field_name}")
        values[field_name] = _coerce(source, f"{key}.{field_name}", kind, table[field_name])
    cls = {"box": Box, "cylinder": Cylinder, "point": PointMass}[shape]
    body = cls(name=key, **values)
    try:
        body.validate()
    except PhysicsError as err:
        raise ManifestError(f"{source}: {err}") from None
    return body


def _positive(source: str, key: str, value: float, allow_zero: bool = False) -> None:
    if value < 0.0 or (value == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ManifestError(f"{source}: {key} must be {bound}, got {value!r}")


def _configurations(source: str, bus, payloads: dict, table) -> tuple:
    """Configurations from ``[deployment]``: either ``order`` (stages 0..N) or an explicit list
    ``configurations = [{name = "...", aboard = [...]}, ...]``."""
    check_table(source, "deployment", table, {"order", "configurations"}, ManifestError)
    if ("order" in table) == ("configurations" in table):
        raise ManifestError(
            f"{source}: [deployment] needs exactly one of deployment.order or deployment.configurations"
        )
    try:
        if "order" in table:
            order = _coerce(source, "deployment.order", "strings", table["order"])
            configs = deployment_configurations(bus, payloads, order)
        else:
            entries = table["configurations"]
            if not isinstance(entries, list) or not entries:
                raise ManifestError(f"{source}: deployment.configurations must be a non-empty list of tables")
            configs = []
            for index, entry in enumerate(entries):
                key = f"deployment.configurations[{index}]"
                spec = _section(source, key, entry, {"name": ("str", ""), "aboard": ("strings", REQUIRED)})
                configs.append(configuration(bus, payloads, spec["aboard"], stage=index, name=spec["name"]))
    except PhysicsError as err:
        raise ManifestError(f"{source}: {err}") from None
    if len(configs) < 2:
        raise ManifestError(f"{source}: [deployment] must give at least 2 configurations")
    for k, config in enumerate(configs):
        for j in range(k):
            if configs[j].name == config.name:
                raise ManifestError(
                    f"{source}: configurations {j} and {k} have the same name {config.name!r}"
                )
            if set(configs[j].aboard) == set(config.aboard):
                raise ManifestError(
                    f"{source}: configurations {j} ({configs[j].name!r}) and {k} ({config.name!r}) have the "
                    f"same payloads aboard {sorted(config.aboard)}: no response can tell them apart"
                )
    return tuple(configs)


def reachable_rate(manifest: Manifest, duration: float) -> float:
    """A bound (rad/s) on any body-rate component the manifest's gyro can read within ``duration``
    s of actuation: the rate limit (no sequence starts beyond it), plus what every actuator at once
    adds over the duration about the smallest principal inertia of any configuration (thrusters
    and wheels at full output with 5 sigma of output error, the rods in the field, the disturbance
    at 5 sigma), plus 10 sigma of the gyro's noise and bias. Telemetry beyond it was not recorded
    by this deployer under a sequence (a unit slip of deg/s for rad/s, a corrupt file)."""
    noise, wheels, rods = manifest.noise, manifest.wheels, manifest.magnetorquers
    stall = wheels.motor_constant * wheels.supply_voltage / wheels.resistance
    torque = (
        stall * manifest.n_wheels * (1 + 5 * noise.wheel_voltage_sigma)
        + 3 * rods.max_dipole * float(np.linalg.norm(rods.field_inertial)) * (1 + 5 * noise.dipole_sigma)
        + 5 * math.sqrt(3) * noise.disturbance_torque_sigma
    )
    reach = 0.0
    for config in manifest.configurations:
        thrust = manifest.thrusters.torque_about(config.massprops.com)
        most = torque + float(np.linalg.norm(thrust, axis=0).sum()) * (1 + 5 * noise.thruster_scale_sigma)
        reach = max(reach, most / float(np.linalg.eigvalsh(config.massprops.inertia)[0]) * duration)
    gyro = manifest.gyro
    return manifest.simulation.rate_limit + reach + 10 * (gyro.noise_sigma + gyro.bias_sigma)


def parse_manifest(data: dict, source: str = "<manifest>") -> Manifest:
    """Validate a manifest already read from TOML (``data``) and build its configurations."""
    check_table(source, "", data, TOP_LEVEL, ManifestError)
    for required in sorted(TOP_LEVEL - OPTIONAL_SECTIONS - {"name", "description"}):
        if required not in data:
            raise ManifestError(f"{source}: missing required section [{required}]")
    sections = {name: _section(source, name, data.get(name, {}), SCHEMA[name]) for name in SCHEMA}

    bus = _body(source, "bus", data["bus"])
    if not isinstance(data["payloads"], dict) or not data["payloads"]:
        raise ManifestError(f"{source}: [payloads] must hold at least one payload table")
    payloads = {name: _body(source, f"payloads.{name}", table) for name, table in data["payloads"].items()}
    configs = _configurations(source, bus, payloads, data["deployment"])

    thr = sections["thrusters"]
    _check_thrusters(source, thr)
    _positive(source, "thrusters.pwm_frequency", thr["pwm_frequency"])
    _positive(source, "thrusters.valve_time_constant", thr["valve_time_constant"], allow_zero=True)
    _positive(source, "thrusters.min_on_time", thr["min_on_time"], allow_zero=True)

    whl = sections["wheels"]
    if whl["axes"].shape[1] != 3:
        raise ManifestError(
            f"{source}: wheels.axes must be a list of 3-vectors, got shape {whl['axes'].shape}"
        )
    norms = np.linalg.norm(whl["axes"], axis=1)
    if np.any(norms == 0.0):
        raise ManifestError(f"{source}: wheels.axes has a zero vector: {whl['axes'].tolist()}")
    whl["axes"] = whl["axes"] / norms[:, None]
    for key in ("rotor_inertia", "motor_constant", "resistance", "inductance", "supply_voltage"):
        _positive(source, f"wheels.{key}", whl[key])
    _positive(source, "wheels.friction", whl["friction"], allow_zero=True)

    mtq = sections["magnetorquers"]
    _positive(source, "magnetorquers.max_dipole", mtq["max_dipole"], allow_zero=True)

    gyro = sections["gyro"]
    for key in ("noise_sigma", "bias_sigma"):
        _positive(source, f"gyro.{key}", gyro[key], allow_zero=True)
    _positive(source, "gyro.rate_hz", gyro["rate_hz"])
    for key, value in sections["noise"].items():
        _positive(source, f"noise.{key}", value, allow_zero=True)
    for key, value in sections["uncertainty"].items():
        _positive(source, f"uncertainty.{key}", value, allow_zero=True)
        if value > UNCERTAINTY_LIMIT:
            raise ManifestError(
                f"{source}: uncertainty.{key} {value!r} is above {UNCERTAINTY_LIMIT}: a relative error or "
                "an angle (rad) or a length (m) that large is no longer a small deviation from the manifest"
            )

    sim = sections["simulation"]
    for key in ("dt", "slot_duration", "rate_limit"):
        _positive(source, f"simulation.{key}", sim[key])
    if not 1 <= sim["max_slots"] <= MAX_SLOTS:
        raise ManifestError(
            f"{source}: simulation.max_slots must be in 1..{MAX_SLOTS}, got {sim['max_slots']}"
        )
    _check_steps(source, sim, thr, gyro)
    if sections["noise"]["omega0_sigma"] > sim["rate_limit"]:
        raise ManifestError(
            f"{source}: noise.omega0_sigma {sections['noise']['omega0_sigma']} rad/s is above "
            f"simulation.rate_limit {sim['rate_limit']} rad/s: every episode would start beyond the limit"
        )

    # The rotors' spin-axis inertia is part of the locked-wheel inertia; what is left must still
    # be positive definite (see vecsim.physics.dynamics.Plant).
    wheel_inertia = whl["rotor_inertia"] * whl["axes"].T @ whl["axes"]
    for config in configs:
        if np.linalg.eigvalsh(config.massprops.inertia - wheel_inertia)[0] <= 0.0:
            raise ManifestError(
                f"{source}: configuration '{config.name}': inertia minus the wheels' spin-axis "
                "inertia is not positive definite"
            )

    return Manifest(
        name=_coerce(source, "name", "str", data.get("name", Path(source).stem)),
        source=source,
        configurations=configs,
        thrusters=Thrusters(**thr),
        wheels=Wheels(**whl),
        magnetorquers=Magnetorquers(**mtq),
        gyro=Gyro(**gyro),
        noise=Noise(**sections["noise"]),
        simulation=Simulation(**sim),
        uncertainty=Uncertainty(**sections["uncertainty"]),
        bus=composite([bus], name="bus"),
        digest=content_digest(data),
    )


def _check_thrusters(source: str, thr: dict) -> None:
    """Exactly one of thrusters.torque (3, N) and thrusters.positions with thrusters.forces (N, 3)."""
    geometry = [thr["positions"] is not None, thr["forces"] is not None]
    if (thr["torque"] is not None) == any(geometry):
        raise ManifestError(
            f"{source}: [thrusters] needs either thrusters.torque or thrusters.positions with "
            "thrusters.forces, not both and not neither"
        )
    if thr["torque"] is not None:
        if thr["torque"].shape[0] != 3:
            raise ManifestError(
                f"{source}: thrusters.torque must have 3 rows (x, y, z) and one column per thruster, "
                f"got shape {thr['torque'].shape}"
            )
        return
    if not all(geometry):
        missing = "thrusters.forces" if geometry[0] else "thrusters.positions"
        raise ManifestError(f"{source}: thrusters given by position also need {missing}")
    for key in ("positions", "forces"):
        if thr[key].shape[1] != 3:
            raise ManifestError(
                f"{source}: thrusters.{key} must be a list of 3-vectors, one per thruster, got shape "
                f"{thr[key].shape}"
            )
    if thr["positions"].shape != thr["forces"].shape:
        raise ManifestError(
            f"{source}: thrusters.positions gives {len(thr['positions'])} thrusters and thrusters.forces "
            f"{len(thr['forces'])}"
        )
    weak = np.nonzero(np.linalg.norm(thr["forces"], axis=1) == 0.0)[0]
    if len(weak):
        raise ManifestError(f"{source}: thrusters.forces of thruster {int(weak[0])} is zero")


def steps_in(duration: float, dt: float) -> int | None:
    """Number of whole steps of ``dt`` in ``duration``, or None when it is not a whole number."""
    ratio = duration / dt
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    return n if n >= 1 and abs(n * dt - duration) <= 1e-9 * duration else None


def _check_steps(source: str, sim: dict, thr: dict, gyro: dict) -> None:
    dt = sim["dt"]
    if sim["slot_duration"] / dt > MAX_SLOT_STEPS:
        raise ManifestError(
            f"{source}: simulation.slot_duration {sim['slot_duration']} s is more than {MAX_SLOT_STEPS} "
            f"steps of simulation.dt {dt} s"
        )
    if steps_in(sim["slot_duration"], dt) is None:
        raise ManifestError(
            f"{source}: simulation.slot_duration {sim['slot_duration']} s is not a whole number of "
            f"simulation.dt {dt} s steps"
        )
    if steps_in(1.0 / gyro["rate_hz"], dt) is None:
        raise ManifestError(
            f"{source}: gyro.rate_hz {gyro['rate_hz']} gives a sample period that is not a whole "
            f"number of simulation.dt {dt} s steps"
        )
    if steps_in(sim["slot_duration"], 1.0 / gyro["rate_hz"]) is None:
        raise ManifestError(
            f"{source}: gyro.rate_hz {gyro['rate_hz']} gives no whole number of samples (at least one) "
            f"in a simulation.slot_duration of {sim['slot_duration']} s"
        )
    if dt > 1.0 / thr["pwm_frequency"]:
        raise ManifestError(
            f"{source}: simulation.dt {dt} s is longer than the PWM period "
            f"{1.0 / thr['pwm_frequency']} s (thrusters.pwm_frequency)"
        )
    if thr["min_on_time"] >= 1.0 / thr["pwm_frequency"]:
        raise ManifestError(
            f"{source}: thrusters.min_on_time {thr['min_on_time']} s is not shorter than the PWM period "
            f"{1.0 / thr['pwm_frequency']} s: no thruster could ever fire"
        )


def resolve_config_path(name_or_path: str | Path, kind: str = "manifest") -> Path:
    """A file as given, or a shipped file by name: ``deployer`` -> ``configs/deployer.toml`` (also
    where a folder of that name lies in the working directory, such as a run's ``--out``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = resources.files("vecsim.configs")
    for candidate in (str(name_or_path), f"{name_or_path}.toml"):
        entry = shipped.joinpath(candidate)
        if entry.is_file():
            return Path(str(entry))
    if path.exists():  # a folder: read_toml says so
        return path
    names = sorted(p.name.removesuffix(".toml") for p in shipped.iterdir() if p.name.endswith(".toml"))
    raise ManifestError(f"{kind} {str(name_or_path)!r} is neither a file nor a shipped {kind} {names}")


SHIPPED_FOLDERS = {"manifest": "", "scenario": "scenarios"}  # inside vecsim.configs


def config_reference(name_or_path: str | Path, kind: str = "manifest") -> str:
    """How a run's files record a manifest or scenario (``kind``): a shipped file by its name
    (``deployer6``, ``speed``), which every installation resolves to its own copy, so that the
    run's folder still works in another checkout or on another machine; another existing file by
    its absolute path; anything else (a name already, or a file that is gone) as it is."""
    path = Path(name_or_path)
    if not path.is_file():
        return str(name_or_path)
    folder = Path(str(resources.files("vecsim.configs"))).resolve() / SHIPPED_FOLDERS[kind]
    if path.suffix == ".toml" and path.absolute().parent.resolve() == folder:  # a link in it counts too
        return path.stem
    return str(path.resolve())


def load_manifest(name_or_path: str | Path | Manifest) -> Manifest:
    """Read and validate a manifest TOML file (a path, or the name of a shipped manifest); a
    ``Manifest`` is returned as it is."""
    if isinstance(name_or_path, Manifest):
        return name_or_path
    path = resolve_config_path(name_or_path)
    return parse_manifest(read_toml(path, "manifest", ManifestError), source=str(path))
