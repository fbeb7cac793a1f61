"""Our soft-DTW, barycenters and k-means against tslearn on the same inputs: errors and speed.

    python -m eval.bench.compare_softdtw [--json] [--cases random,env,trace] [--max-iter 10] [--repeats 2]
                                   [--threads 2]

For each case: the largest relative error of our distances (cdist), gradients and barycenter
objective against tslearn's; the adjusted Rand index between tslearn's k-means labels and ours from
the same initial centers, and the relative inertia difference; tslearn's k-means time, ours, and
the speed-up (best of ``--repeats`` runs each, taken in turns). Cases:

* ``random``: 30 random walks of 100 x 3, k = 3;
* ``env``: the environment's workload, 16 independent problems of 30 simulated gyro responses
  (3 configurations x 10 realisations of ``configs/deployer.toml``) of 50 x 3 at 1 Hz, k = 3;
  tslearn solves the 16 one by one, we solve them in one ``fit_batch``;
* ``trace``: the UCR Trace data set shipped with tslearn, 100 x 275 x 1, k = 4.

Then a whole episode of the environment's clustering (``compare_episode``): 10 steps of growing
series, tslearn from scratch at every step against our incremental clusterer. Then the kernels:
soft-DTW cells per second, forward and forward plus backward, at 1000 pairs of
100 x 3, for tslearn's numba kernels (one pair at a time, as tslearn's cdist and barycenter call
them) and ours. ``--threads`` sets ``torch.set_num_threads``; tslearn runs single-threaded
(its default ``n_jobs=None``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch
from sklearn.metrics import adjusted_rand_score
from tslearn.barycenters import softdtw_barycenter as ts_barycenter
from tslearn.clustering import EmptyClusterError, TimeSeriesKMeans
from tslearn.metrics import cdist_soft_dtw as ts_cdist
from tslearn.metrics import soft_dtw as ts_soft_dtw
from tslearn.metrics import soft_dtw_alignment

from eval.bench.workloads import simulated_responses
from vecsim.episodes.labellers import IncrementalClusterer
from vecsim.inputs.cli import bounded_float, bounded_int, positive_int, seed_int
from vecsim.inputs.limits import MAX_GAMMA, MAX_THREADS, MIN_GAMMA
from vecsim.inputs.scenario import Classifier
from vecsim.softdtw import metric as softdtw
from vecsim.softdtw.barycenter import barycenter_objective, softdtw_barycenter
from vecsim.softdtw.f1 import f1_best_permutation
from vecsim.softdtw.kmeans import SoftDTWKMeans
from vecsim.softdtw.metric import cdist_soft_dtw, soft_dtw

CASES = ("random", "env", "trace")


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _interleaved(first, second, repeats: int):
    """Results and best times of ``first`` and ``second``, run in turns ``repeats`` times (so that
    neither always runs right after the other's thread pools)."""
    best = [float("inf"), float("inf")]
    results = [None, None]
    for _ in range(repeats):
        for k, fn in enumerate((first, second)):
            results[k], wall = _timed(fn)
            best[k] = min(best[k], wall)
    return results, best


def _relative(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(np.asarray(b)).max(), 1e-300))


def _problems(case: str, rng) -> tuple[np.ndarray, int]:
    """Series (P, N, T, d) and k of a case."""
    if case == "random":
        return (rng.standard_normal((1, 30, 100, 3)).cumsum(2) * 0.3), 3
    if case == "env":
        X, _ = simulated_responses("deployer", n_problems=16, realisations=10, n_slots=10, seed=0)
        return X, 3
    if case == "trace":
        from tslearn.datasets import CachedDatasets

        X, _, _, _ = CachedDatasets().load_dataset("Trace")
        return X[None], 4
    raise ValueError(f"unknown case {case!r}; cases are {', '.join(CASES)}")


def compare_case(case: str, gamma: float, max_iter: int, seed: int, repeats: int = 2) -> dict:
    rng = np.random.default_rng(seed)
    X, k = _problems(case, rng)
    n_problems, n = X.shape[:2]
    first = X[0]
    # distances and gradients on the first problem (a subset of pairs for the gradients)
    dist_err = _relative(
        cdist_soft_dtw(torch.as_tensor(first), None, gamma).numpy(), ts_cdist(first, gamma=gamma)
    )
    pairs = rng.choice(n, (8, 2))
    x = torch.as_tensor(first[pairs[:, 0]]).requires_grad_()
    soft_dtw(x, torch.as_tensor(first[pairs[:, 1]]), gamma).sum().backward()
    grad_err = 0.0
    for row, (i, j) in enumerate(pairs):
        a, _ = soft_dtw_alignment(first[i], first[j], gamma=gamma)
        ref = 2 * (a.sum(1)[:, None] * first[i] - a @ first[j])
        grad_err = max(grad_err, _relative(x.grad[row].numpy(), ref))
    # barycenter of the first cluster-sized group, same init
    members = first[: n // k]
    ours_bar = softdtw_barycenter(members, gamma, init=members[0]).numpy()
    ts_bar = ts_barycenter(members, gamma=gamma, init=members[0], max_iter=100)

    def objective(z):
        w = torch.ones(1, len(members), dtype=torch.float64)
        return barycenter_objective(torch.as_tensor(z)[None], torch.as_tensor(members)[None], w, gamma)[
            0
        ].item()

    bar_err = (objective(ours_bar) - objective(ts_bar)) / abs(objective(ts_bar))
    # k-means from the same initial centers, problem by problem for tslearn, batched for us
    init = np.stack([X[p, rng.choice(n, k, replace=False)] for p in range(n_problems)])
    (refs, ours), (ts_time, our_time) = _interleaved(
        lambda: [
            TimeSeriesKMeans(
                k, metric="softdtw", max_iter=max_iter, metric_params={"gamma": gamma}, init=init[p]
            ).fit(X[p])
            for p in range(n_problems)
        ],
        lambda: SoftDTWKMeans(k, gamma=gamma, max_iter=max_iter, init=init).fit_batch(X),
        repeats,
    )
    ari = min(adjusted_rand_score(refs[p].labels_, ours.labels_[p]) for p in range(n_problems))
    inertia = max(abs(ours.inertia_[p] - refs[p].inertia_) / refs[p].inertia_ for p in range(n_problems))
    return {
        "case": case,
        "shape": list(X.shape),
        "k": k,
        "gamma": gamma,
        "max_iter": max_iter,
        "dist_rel_err": dist_err,
        "grad_rel_err": grad_err,
        "barycenter_objective_rel_diff": bar_err,
        "min_ari": ari,
        "max_inertia_rel_diff": inertia,
        "tslearn_s": ts_time,
        "ours_s": our_time,
        "speedup": ts_time / our_time,
    }


def compare_episode(
    gamma: float, max_iter: int, seed: int, repeats: int = 2, steps: int = 10, n_problems: int = 16
) -> dict:
    """A whole episode's clustering on the environment's workload: the series grow by one slot (5
    samples) per step; tslearn's k-means solves every step of every problem from scratch (the
    paper-style reward), our incremental clusterer carries each problem's clustering from step to
    step (``vecsim.episodes.labellers``), all problems batched. Times (best of ``repeats``, in turns) and
    the F1 of both against the true configurations, step by step."""
    X, truth = simulated_responses(
        "deployer", n_problems=n_problems, realisations=10, n_slots=steps, seed=seed
    )
    per_slot, k = X.shape[2] // steps, 3
    settings = Classifier(gamma=gamma, max_iter=max_iter)

    def theirs():
        f1 = np.zeros((steps, len(X)))
        for s in range(steps):
            for p in range(len(X)):
                km = TimeSeriesKMeans(k, metric="softdtw", max_iter=max_iter, metric_params={"gamma": gamma},
                                      random_state=np.random.RandomState([seed, p, s]))  # fmt: skip
                try:
                    km.fit(X[p, :, : (s + 1) * per_slot])
                except EmptyClusterError:  # tslearn sets the labels, then raises
                    pass
                f1[s, p] = f1_best_permutation(km.labels_, truth[p], n_classes=k)[0]
        return f1

    def ours():
        clusterer = IncrementalClusterer(settings)
        streams = [np.random.RandomState([seed, p]) for p in range(len(X))]
        f1 = np.zeros((steps, len(X)))
        for s in range(steps):
            labels = clusterer.labels(
                torch.as_tensor(X[:, :, : (s + 1) * per_slot]), list(range(len(X))), k, streams
            )
            f1[s] = f1_best_permutation(labels, truth, n_classes=k)[0]
        return f1

    (ts_f1, our_f1), (ts_time, our_time) = _interleaved(theirs, ours, repeats)
    return {
        "shape": list(X.shape), "steps": steps, "gamma": gamma, "max_iter": max_iter,
        "tslearn_s": ts_time, "ours_s": our_time, "speedup": ts_time / our_time,
        "tslearn_mean_f1": float(ts_f1.mean()), "ours_mean_f1": float(our_f1.mean()),
        "f1_agreement": float(np.isclose(ts_f1, our_f1).mean()),
        "mean_abs_f1_diff": float(np.abs(ts_f1 - our_f1).mean()),
    }  # fmt: skip


def _tslearn_kernels(length: int):
    """tslearn's numba kernels with no Python wrapper: the value, and value plus alignment."""
    from tslearn.metrics._masks import _njit_compute_mask
    from tslearn.metrics._soft_dtw import (
        _njit_accumulated_matrix,
        _njit_accumulated_matrix_from_distance_matrix,
        _njit_soft_dtw_grad,
    )

    mask = _njit_compute_mask(length, length, 0, None, None)

    def forward(x, y, gamma):
        return _njit_accumulated_matrix(x, y, mask, gamma)[-1, -1]

    def forward_backward(x, y, gamma):
        d = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
        r = _njit_accumulated_matrix_from_distance_matrix(d, mask, gamma)
        return _njit_soft_dtw_grad(d, r, gamma)

    return forward, forward_backward


def kernel_rates(n_pairs: int = 1000, length: int = 100, d: int = 3, gamma: float = 1.0) -> dict:
    """Cells per second of tslearn (public functions, and its bare numba kernels, pair by pair)
    and of ours (one batch of all pairs); best of 3 runs each."""
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((n_pairs, length, d)), rng.standard_normal((n_pairs, length, d))
    cells = n_pairs * length * length
    sample = max(1, n_pairs // 5)  # tslearn's rate per pair is constant: time a fifth of the pairs
    bare_fwd, bare_both = _tslearn_kernels(length)
    rows = {"pairs": n_pairs, "length": length, "d": d}
    for name, fn in [
        ("tslearn_fwd", lambda a, b: ts_soft_dtw(a, b, gamma=gamma)),
        ("tslearn_fwd_bwd", lambda a, b: soft_dtw_alignment(a, b, gamma=gamma)),
        ("tslearn_kernel_fwd", lambda a, b: bare_fwd(a, b, gamma)),
        ("tslearn_kernel_fwd_bwd", lambda a, b: bare_both(a, b, gamma)),
    ]:
        fn(x[0], y[0])  # numba compiles on the first call
        t = min(_timed(lambda f=fn: [f(x[i], y[i]) for i in range(sample)])[1] for _ in range(3))
        rows[name] = sample * length**2 / t
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    for backend in ["torch"] + (["kernel"] if softdtw.KERNEL_BUILT else []):
        soft_dtw(xt[:10], yt[:10], gamma, backend=backend)
        t = min(_timed(lambda b=backend: soft_dtw(xt, yt, gamma, backend=b))[1] for _ in range(3))
        rows[f"ours_{backend}_fwd"] = cells / t
        xg = xt.clone().requires_grad_()
        t = min(
            _timed(lambda b=backend, xg=xg: soft_dtw(xg, yt, gamma, backend=b).sum().backward())[1]
            for _ in range(3)
        )
        rows[f"ours_{backend}_fwd_bwd"] = cells / t
    return rows


def print_table(result: dict) -> None:
    print(f"soft-DTW against tslearn; torch threads {result['torch_threads']}, tslearn single-threaded")
    print(
        f"{'case':<7} {'shape':<16} {'dist err':>9} {'grad err':>9} {'bary obj':>9} {'ARI':>5} "
        f"{'inertia':>8} {'tslearn s':>10} {'ours s':>8} {'speed-up':>9}"
    )
    for r in result["cases"]:
        shape = "x".join(str(v) for v in r["shape"])
        print(
            f"{r['case']:<7} {shape:<16} {r['dist_rel_err']:>9.1e} {r['grad_rel_err']:>9.1e} "
            f"{r['barycenter_objective_rel_diff']:>9.1e} {r['min_ari']:>5.2f} "
            f"{r['max_inertia_rel_diff']:>8.1e} {r['tslearn_s']:>10.2f} {r['ours_s']:>8.3f} "
            f"{r['speedup']:>8.1f}x"
        )
    e = result.get("episode")
    if e is not None:
        print(
            f"\nepisode: {e['steps']} steps of growing series, {'x'.join(str(v) for v in e['shape'])} at "
            f"the end, gamma {e['gamma']}, max_iter {e['max_iter']}: tslearn from scratch every step "
            f"{e['tslearn_s']:.2f} s, ours incremental {e['ours_s']:.3f} s, {e['speedup']:.1f}x;"
            f" mean F1 {e['tslearn_mean_f1']:.3f} and {e['ours_mean_f1']:.3f},"
            f" equal on {e['f1_agreement']:.0%} of steps"
        )
    k = result["kernels"]
    if k is None:
        return
    print(f"\nkernel cells/s at {k['pairs']} pairs of {k['length']} x {k['d']}:")
    print(f"{'':<26} {'forward':>10} {'fwd + bwd':>10}")
    print(f"{'tslearn, public functions':<26} {k['tslearn_fwd']:>10.3g} {k['tslearn_fwd_bwd']:>10.3g}")
    print(
        f"{'tslearn, bare numba kernel':<26} {k['tslearn_kernel_fwd']:>10.3g} "
        f"{k['tslearn_kernel_fwd_bwd']:>10.3g}"
    )
    for name in ("torch", "kernel"):
        if f"ours_{name}_fwd" in k:
            fwd, both = k[f"ours_{name}_fwd"], k[f"ours_{name}_fwd_bwd"]
            print(
                f"{'ours, ' + name:<26} {fwd:>10.3g} {both:>10.3g}   ({fwd / k['tslearn_kernel_fwd']:.1f}x, "
                f"{both / k['tslearn_kernel_fwd_bwd']:.1f}x the bare numba kernel)"
            )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench.compare_softdtw", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--cases", default=",".join(CASES), help=f"comma-separated subset of {','.join(CASES)}"
    )
    parser.add_argument(
        "--gamma", type=bounded_float(MAX_GAMMA, MIN_GAMMA), default=1.0,
        help="soft-DTW gamma (default 1.0, tslearn's)",
    )  # fmt: skip
    parser.add_argument(
        "--max-iter", type=positive_int, default=10, help="k-means iterations, both sides (default 10)"
    )
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the random case and of the initial centers"
    )
    parser.add_argument(
        "--repeats", type=positive_int, default=2,
        help="k-means runs per side, taken in turns; the best time of each is kept (default 2)",
    )  # fmt: skip
    parser.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=2,
        help=f"torch.set_num_threads, 1..{MAX_THREADS:,} (default 2)",
    )  # fmt: skip
    parser.add_argument("--no-kernels", action="store_true", help="skip the cells-per-second measurement")
    parser.add_argument("--no-episode", action="store_true", help="skip the whole-episode clustering row")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    unknown = [c for c in cases if c not in CASES]
    if not cases:
        print(f"error: --cases names no case; cases are {', '.join(CASES)}", file=sys.stderr)
        return 2
    if unknown:
        print(f"error: unknown case(s) {unknown}; cases are {', '.join(CASES)}", file=sys.stderr)
        return 2
    if len(set(cases)) < len(cases):
        print(f"error: --cases {args.cases!r} names a case twice (it would be run and reported twice)",
              file=sys.stderr)  # fmt: skip
        return 2
    torch.set_num_threads(args.threads)
    result = {
        "torch_threads": torch.get_num_threads(),
        "cases": [compare_case(c, args.gamma, args.max_iter, args.seed, args.repeats) for c in cases],
        "episode": None
        if args.no_episode
        else compare_episode(args.gamma, args.max_iter, args.seed, args.repeats),
        "kernels": None if args.no_kernels else kernel_rates(gamma=args.gamma),
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result)  # without the kernel table under --no-kernels
    return 0


if __name__ == "__main__":
    sys.exit(main())
