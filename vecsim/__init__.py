"""Batched deployer simulator, soft-DTW clustering and the environments built on them.

The subpackages, from the bottom up (each imports only those before it): ``inputs`` (files, limits,
the manifest, scenarios, sequences), ``physics``, ``softdtw``, ``identification``, ``episodes``
(the batched core), ``envs`` (TorchRL and gymnasium; importing it registers ``Deployer-v0``).
"""
