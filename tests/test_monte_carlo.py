"""The Bayes limit by Monte Carlo over the hardware: the linearised evidence where the hardware is
exact, and the linearised limit's answers where it is not."""

import numpy as np
import torch

from tests.helpers import SEQUENCE
from vecsim.identification.likelihood import classify_by_likelihood
from vecsim.identification.methods import build_method
from vecsim.identification.monte_carlo import classify_by_monte_carlo, hardware_shifts
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.sequence import load_sequence
from vecsim.physics.hardware import draw_spacecraft
from vecsim.physics.simulate import simulate


def test_without_hardware_deviations_every_draw_is_the_linearised_likelihood(deployer):
    """At uncertainty 0 every draw is the exact hardware: its shifts vanish and the evidence is the
    likelihood of the output errors alone, to rounding."""
    sequence = load_sequence(SEQUENCE, deployer)
    configurations = list(deployer.configurations)
    shifts = hardware_shifts(deployer, sequence, configurations, 0.0, draws=8)
    assert torch.count_nonzero(shifts) == 0
    out = simulate(deployer, 1, sequence, realisations=3, seed=4)
    drawn = classify_by_monte_carlo(
        deployer, sequence, out["t"], out["omega_measured"], configurations, shifts
    )
    linear = classify_by_likelihood(
        deployer, sequence, out["t"], out["omega_measured"], configurations=configurations
    )
    for a, b in zip(drawn, linear):
        assert a["nearest"] == b["nearest"]
        assert np.allclose(list(a["log_likelihood"].values()), list(b["log_likelihood"].values()), rtol=1e-10)
        assert all(abs(n - 8) < 1e-6 for n in a["effective_draws"].values())  # equal weights


def test_the_drawn_limit_answers_as_the_linearised_one_on_hardware_drawn_at_the_reference_level():
    """deployer6 spacecraft drawn at the manifest's reference [uncertainty]: with 2,000 hardware
    draws the Monte Carlo limit names the nearest configuration the linearised limit does, and its
    posteriors sum to one."""
    manifest = load_manifest("deployer6")
    sequence = load_sequence(SEQUENCE, manifest)
    configurations = list(manifest.configurations)
    drawn = build_method("limit-mc", None, manifest, sequence, configurations, uncertainty=1.0)
    linear = build_method("limit", None, manifest, sequence, configurations, uncertainty=1.0)
    for stage in (1, 4):
        craft = draw_spacecraft(manifest, 3, seed=20 + stage, uncertainty=1.0)
        out = simulate(manifest, stage, sequence, realisations=3, seed=30 + stage, spacecraft=craft)
        a = drawn.identify(out["t"], out["omega_measured"])
        b = linear.identify(out["t"], out["omega_measured"])
        assert [r["nearest"] for r in a] == [r["nearest"] for r in b]
        posterior = drawn.probabilities(a)
        assert all(abs(sum(p.values()) - 1) < 1e-12 for p in posterior)
