"""Evaluation: comparisons with peers, benchmarks, robustness, identification, figures."""
