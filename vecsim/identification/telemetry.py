"""Gyro telemetry from a file: a CSV with header ``t,wx,wy,wz`` (s since the sequence started,
rad/s in body axes; ``wheel1..wheelM`` rad/s relative to the body for least squares) or the npz that
``python -m vecsim.physics.simulate`` writes (``t``, ``omega_measured`` and ``wheel_speed``, each of
one or several realisations). Every reader refuses (``TelemetryError``) what is not a recording in
those units, naming the file, the sample and the value.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from vecsim.identification.preprocessing import TelemetryError
from vecsim.inputs.files import read_csv_columns
from vecsim.inputs.limits import MAX_GYRO_RATE

COLUMNS = ("t", "wx", "wy", "wz")


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not zipfile.is_zipfile(path):  # else numpy tries it as a pickle and says so
        raise TelemetryError(f"{path}: not an npz archive (numpy.savez writes a zip file)")
    try:
        data = np.load(path, allow_pickle=False)
        files = sorted(data.files)
        missing = [key for key in ("t", "omega_measured") if key not in files]
        if missing:
            raise TelemetryError(f"{path}: npz has no {missing[0]!r} array (arrays: {files})")
        t, rates = data["t"], data["omega_measured"]
    except TelemetryError:
        raise
    except Exception as err:  # a damaged zip, an object array, a foreign file: numpy raises many types
        raise TelemetryError(
            f"{path}: not a readable npz of telemetry ({type(err).__name__}: {err})"
        ) from None
    for name, array in (("t", t), ("omega_measured", rates)):
        if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
            raise TelemetryError(f"{path}: {name} holds {array.dtype} values, not real numbers")
    if t.ndim != 1 or rates.ndim not in (2, 3):
        raise TelemetryError(
            f"{path}: t must be (T,) and omega_measured (T, 3) or (R, T, 3), got {t.shape} and {rates.shape}"
        )
    return t.astype(float), (rates[None] if rates.ndim == 2 else rates).astype(float)


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    columns = read_csv_columns(path, "telemetry CSV", TelemetryError)
    missing = [c for c in COLUMNS if c not in columns]
    if missing:
        raise TelemetryError(f"{path}: missing column(s) {missing}; the header must be t,wx,wy,wz")
    if not columns["t"]:
        raise TelemetryError(f"{path}: no samples")
    array = np.column_stack([columns[c] for c in COLUMNS])  # C order, as the npz reader gives
    return array[:, 0], array[None, :, 1:]


def read_wheel_speeds(path: Path, wheels: int) -> np.ndarray:
    """Wheel speeds (R, T, M) rad/s relative to the body from a telemetry file (``read_telemetry``
    has checked its times and rates): the npz's ``wheel_speed``, or the CSV's ``wheel1..wheelM``."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        data = np.load(path, allow_pickle=False)
        if "wheel_speed" not in data.files:
            raise TelemetryError(
                f"{path}: least squares needs the wheel speeds: npz has no 'wheel_speed' array"
            )
        speeds = np.asarray(data["wheel_speed"], dtype=float)
        speeds = speeds[None] if speeds.ndim == 2 else speeds
    else:
        columns = read_csv_columns(path, "telemetry CSV", TelemetryError)
        names = [f"wheel{m + 1}" for m in range(wheels)]
        missing = [c for c in names if c not in columns]
        if missing:
            raise TelemetryError(f"{path}: least squares needs the wheel speeds: missing column(s) {missing}")
        speeds = np.column_stack([columns[c] for c in names])[None]
    if speeds.ndim != 3 or speeds.shape[-1] != wheels:
        raise TelemetryError(
            f"{path}: wheel speeds of shape {speeds.shape}, the manifest has {wheels} wheels"
        )
    if not np.isfinite(speeds).all():
        bad = np.argwhere(~np.isfinite(speeds))[0]
        raise TelemetryError(f"{path}: NaN or infinite wheel speed at sample {int(bad[1])}")
    return speeds


def read_telemetry(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) s and rates (R, T, 3) rad/s from a CSV (one series) or a simulate npz."""
    path = Path(path)
    if path.is_dir():
        raise TelemetryError(f"{path}: is a directory, not a telemetry file")
    if not path.exists():
        raise TelemetryError(f"{path}: no such telemetry file")
    t, rates = _read_npz(path) if path.suffix.lower() == ".npz" else _read_csv(path)
    if rates.shape[0] == 0:
        raise TelemetryError(f"{path}: holds no series (omega_measured of shape {rates.shape})")
    if rates.shape[-1] != 3:
        raise TelemetryError(
            f"{path}: rates of shape {rates.shape} have {rates.shape[-1]} components a sample, "
            "not 3 (x, y, z)"
        )
    if rates.shape[-2] != t.shape[0]:
        raise TelemetryError(f"{path}: rates of shape {rates.shape} do not match {t.shape[0]} times")
    bad = np.argwhere(~np.isfinite(rates).all(-1) | ~np.isfinite(t)[None])
    if len(bad):
        raise TelemetryError(
            f"{path}: NaN or infinite value at sample {int(bad[0][-1])} (t = {t[bad[0][-1]]})"
        )
    check_rates(path, t, rates, MAX_GYRO_RATE, "above the measurement range of spacecraft rate gyros")
    steps = np.diff(t)
    if len(steps) and (steps <= 0).any():
        k = int(np.argmax(steps <= 0)) + 1
        raise TelemetryError(f"{path}: time is not increasing at sample {k} (t = {t[k - 1]} then {t[k]})")
    return t, rates


def check_rates(path, t: np.ndarray, rates: np.ndarray, bound: float, why: str) -> None:
    """Refuse (TelemetryError) rates (R, T, 3) rad/s of which a component exceeds ``bound``."""
    over = np.argwhere(np.abs(rates) > bound)
    if len(over):
        r, k, axis = (int(i) for i in over[0])
        raise TelemetryError(
            f"{path}: rate {rates[r, k, axis]:.6g} rad/s about {'xyz'[axis]} at t = {t[k]:g} s is beyond "
            f"{bound:.3g} rad/s, {why}: not a recording of this deployer in rad/s"
        )
