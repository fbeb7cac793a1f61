"""Simulate one configuration of a deployer under an actuation sequence.

    python -m vecsim.physics.simulate --manifest configs/deployer.toml --stage 1 \\
        --sequence configs/sequences/thrusters4.json --realisations 10 --seed 0 \\
        --out stage1.npz --plot stage1.png

The npz holds ``t`` (T,) s, ``omega_measured`` and ``omega_true`` (R, T, 3) rad/s, ``quaternion``
(R, T, 4), ``wheel_speed`` and ``wheel_current`` (R, T, M) rad/s and A, the stage's ``inertia``
(3, 3) kg m^2 and ``com`` (3,) m, plus ``thruster_on_time`` (R, N) s and ``wheel_energy`` (R, M) J.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from vecsim.inputs.cli import (
    UsageError,
    device,
    input_file,
    integer_flag,
    output_file,
    positive_int,
    replaceable,
    seed_int,
    writable_dir,
)
from vecsim.inputs.files import replacing, write_figure
from vecsim.inputs.manifest import Manifest, ManifestError, load_manifest
from vecsim.inputs.sequence import Sequence, SequenceError, load_sequence
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.hardware import Spacecraft, gyro_reading, plant_as_built
from vecsim.physics.noise import draw_realisation, measure_rates
from vecsim.physics.rollout import gyro_period_steps, run_sequence


def simulate(
    manifest: Manifest,
    stage: int,
    sequence: Sequence,
    realisations: int = 10,
    seed: int = 0,
    noise: bool = True,
    omega0: np.ndarray | None = None,
    dtype=torch.float64,
    device=None,
    spacecraft: Spacecraft | None = None,
) -> dict:
    """Simulate ``realisations`` noisy copies of configuration ``stage``; return numpy arrays.

    ``omega0`` (3,) rad/s replaces the drawn initial rate when given. With ``noise=False`` every
    realisation is the nominal spacecraft and the gyro is perfect. ``spacecraft``
    (``vecsim.physics.hardware.draw_spacecraft``, batch (realisations,)) gives each realisation's
    hardware as built in place of the manifest's and of its drawn output errors; ``seed`` then
    draws only what changes between recordings.
    """
    config = manifest.configuration(stage)
    generator = torch.Generator().manual_seed(seed) if noise else None
    realisation = draw_realisation(manifest, (realisations,), generator, dtype=dtype, device=device)
    if spacecraft is None:
        plant = Plant.of_configurations(manifest, [config], realisation, (realisations,), 0, dtype, device)
    else:
        if spacecraft.gyro_error.shape[:-2] != (realisations,):
            held = tuple(spacecraft.gyro_error.shape[:-2])
            raise ValueError(f"spacecraft holds {held} spacecraft, not ({realisations},)")
        plant = plant_as_built(manifest, [config], spacecraft, realisation)
        realisation = plant.realisation
    rate0 = realisation.omega0 if omega0 is None else torch.as_tensor(omega0, dtype=dtype, device=device)
    state = initial_state(plant, rate0)
    actions = torch.as_tensor(sequence.actions, dtype=dtype, device=device)
    _, t, samples, usage = run_sequence(
        plant, state, actions, sequence.durations, gyro_period_steps(manifest)
    )
    read = samples.omega if spacecraft is None else gyro_reading(samples.omega, spacecraft)
    measured = measure_rates(read, realisation.gyro_bias, manifest.gyro.noise_sigma, generator)
    arrays = {
        "t": t,
        "omega_measured": measured,
        "omega_true": samples.omega,
        "quaternion": samples.quaternion,
        "wheel_speed": samples.wheel_speed,
        "wheel_current": samples.wheel_current,
        "thruster_on_time": usage.thruster_on_time,
        "wheel_energy": usage.wheel_energy,
    }
    out = {key: value.detach().cpu().numpy() for key, value in arrays.items()}
    out["inertia"] = config.massprops.inertia
    out["com"] = config.massprops.com
    out["stage"] = np.array(stage)
    out["configuration"] = np.array(config.name)
    out["manifest"] = np.array(manifest.name)
    out["manifest_digest"] = np.array(manifest.digest)  # the content it was simulated with
    return out


def plot(result: dict, path: Path, title: str) -> None:
    """Body rates of every realisation (measured, thin) with the true rates (dashed), one panel per axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = result["t"]
    for axis, (ax, label) in enumerate(zip(axes, ("x", "y", "z"))):
        for r in range(result["omega_measured"].shape[0]):
            ax.plot(t, result["omega_measured"][r, :, axis] * 1e3, lw=0.6, alpha=0.6)
            ax.plot(t, result["omega_true"][r, :, axis] * 1e3, "k--", lw=0.5, alpha=0.5)
        ax.set_ylabel(f"omega_{label} [mrad/s]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    write_figure(fig, path)


MAX_OMEGA0 = 1.0  # rad/s, 57 deg/s: ten times any termination limit a deployer would use


def _omega0(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--omega0 must be X,Y,Z in rad/s, got {text!r}") from None
    if len(values) != 3 or not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"--omega0 must be 3 finite numbers X,Y,Z, got {text!r}")
    if max(abs(v) for v in values) > MAX_OMEGA0:
        raise argparse.ArgumentTypeError(
            f"--omega0 {text}: a component beyond {MAX_OMEGA0} rad/s is not a deployer's rate"
        )
    return np.array(values)


MAX_OUTPUT_BYTES = 2 * 1024**3  # what one simulate call may hold in memory for its output


def output_bytes(manifest: Manifest, sequence: Sequence, realisations: int) -> int:
    """Bytes of the float64 arrays ``simulate`` returns for ``realisations`` spacecraft."""
    samples = 1 + sum(round(d / manifest.simulation.dt) for d in sequence.durations) // gyro_period_steps(
        manifest
    )
    per_sample = 3 + 3 + 4 + 2 * manifest.n_wheels  # rates measured and true, quaternion, wheels
    return 8 * realisations * samples * per_sample


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m vecsim.physics.simulate",
        description="Simulate one deployer configuration under an actuation sequence and save the "
        "sampled response (npz, optionally a plot).",
    )
    parser.add_argument(
        "--manifest", required=True, help="manifest TOML file, or a shipped name such as 'deployer'"
    )
    parser.add_argument(
        "--stage", type=integer_flag, required=True, help="configuration index (0 = all payloads aboard)"
    )
    parser.add_argument(
        "--sequence", type=input_file, required=True, help="actuation sequence JSON (see docs/MODEL.md)"
    )
    parser.add_argument(
        "--omega0", type=_omega0, default=None,
        help="initial body rate X,Y,Z rad/s (default: drawn from the manifest's omega0_sigma)",
    )  # fmt: skip
    parser.add_argument(
        "--realisations", type=positive_int, default=10,
        help="noisy simulations of the configuration (default 10)",
    )  # fmt: skip
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of every noise draw (default 0)")
    parser.add_argument(
        "--no-noise", action="store_true", help="nominal actuators, no disturbance, perfect gyro"
    )
    parser.add_argument("--float32", action="store_true", help="simulate in float32 (default float64)")
    parser.add_argument(
        "--device", type=device, default="cpu", help="torch device: cpu or cuda (default cpu)"
    )
    parser.add_argument("--out", required=True, type=output_file(".npz"), help="output file, ending in .npz")
    parser.add_argument(
        "--plot", type=output_file(".png", ".pdf", ".svg"), default=None,
        help="also write a figure of the body rates (.png, .pdf or .svg)",
    )  # fmt: skip
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out or --plot file")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        for flag, path in (("--out", args.out), ("--plot", args.plot)):
            if path is not None:
                replaceable(path, args.overwrite, flag)
        manifest = load_manifest(args.manifest)
        config = manifest.configuration(args.stage)
        sequence = load_sequence(args.sequence, manifest)
        need = output_bytes(manifest, sequence, args.realisations)
        if need > MAX_OUTPUT_BYTES:
            most = args.realisations * MAX_OUTPUT_BYTES // need
            raise UsageError(
                f"--realisations {args.realisations} would need {need / 1e9:.1f} GB for this sequence; "
                f"at most {most} fit in {MAX_OUTPUT_BYTES / 1e9:.1f} GB"
            )
        result = simulate(
            manifest, args.stage, sequence, realisations=args.realisations, seed=args.seed,
            noise=not args.no_noise, omega0=args.omega0,
            dtype=torch.float32 if args.float32 else torch.float64, device=args.device,
        )  # fmt: skip
        bad = [
            k
            for k in ("omega_true", "omega_measured", "quaternion", "wheel_speed")
            if not np.isfinite(result[k]).all()
        ]
        if bad:
            raise UsageError(
                f"the simulation diverged ({', '.join(bad)} not finite): the initial rate, a torque or a "
                f"noise level of {args.manifest} (or --omega0) is too large to integrate"
            )
        writable_dir(args.out.parent, "--out")
        # through a handle: np.savez would append .npz to a name that lacks it
        with replacing(args.out) as tmp, open(tmp, "wb") as handle:
            np.savez(handle, **result)
        peak = np.abs(result["omega_true"]).max()
        on_time, energy = result["thruster_on_time"].sum(-1).mean(), result["wheel_energy"].sum(-1).mean()
        print(
            f"{manifest.name} stage {args.stage} ({config.name}): {args.realisations} realisations, "
            f"{len(sequence)} slots, {result['t'][-1]:.1f} s, {len(result['t'])} samples; "
            f"peak |omega| {peak:.3e} rad/s; thruster on-time {on_time:.2f} s; "
            f"wheel energy {energy:.3g} J -> {args.out}"
        )
        if args.plot is not None:
            writable_dir(args.plot.parent, "--plot")
            plot(result, args.plot, f"{manifest.name}: {config.name}")
            print(f"plot -> {args.plot}")
    except (ManifestError, SequenceError, UsageError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
