"""Shipped manifests (``*.toml``), scenarios and actuation sequences, installed as ``vecsim.configs``."""
