"""Peers and benchmarks: what our stack is measured against, and the measurements.

* ``numpy_sim``: the per-spacecraft numpy simulator of the same model (the paper-style peer);
* ``reference_env``: the paper-style environment (numpy one spacecraft at a time, tslearn k-means);
* ``workloads``: clustering problems made by the simulator;
* ``compare_softdtw``: soft-DTW, barycenters and k-means against tslearn
  (``python -m eval.bench.compare_softdtw``);
* ``sim``, ``env``, ``train``, ``update``, ``design``: the benchmarks, one module each, run by
  ``cli`` (``python -m eval.bench``).
"""

import warnings

# tslearn warns on import that its optional hdf5 support (h5py) is missing; nothing here uses it
warnings.filterwarnings("ignore", message="h5py not installed", category=UserWarning)
