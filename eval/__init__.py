"""What a user runs after a deployment event: identification from telemetry (``identify``), the
noise sweep (``robustness``), a run's figures (``plots``) and the open-loop baselines
(``baselines``). The peers and benchmarks are in ``eval.bench``."""
