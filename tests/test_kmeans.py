"""SoftDTWKMeans against tslearn's TimeSeriesKMeans(metric="softdtw"): same init, same labels."""

import numpy as np
import pytest
from sklearn.base import clone, is_clusterer
from sklearn.metrics import adjusted_rand_score
from tslearn.clustering import EmptyClusterError as TslearnEmptyClusterError
from tslearn.clustering import TimeSeriesKMeans
from tslearn.datasets import CachedDatasets

from eval.bench.workloads import simulated_responses
from vecsim.softdtw.kmeans import EmptyClusterError, SoftDTWKMeans


@pytest.fixture(scope="module")
def responses():
    """Simulated gyro responses of the reference deployer: 4 problems of 30 series (3 x 10)."""
    return simulated_responses("deployer", n_problems=4, realisations=10, n_slots=6, seed=3)


def test_same_labels_as_tslearn_from_the_same_centers(responses):
    X, _ = responses
    rng = np.random.default_rng(0)
    for p in range(2):
        init = X[p, rng.choice(30, 3, replace=False)]
        ref = TimeSeriesKMeans(n_clusters=3, metric="softdtw", max_iter=5, init=init).fit(X[p])
        ours = SoftDTWKMeans(n_clusters=3, max_iter=5, init=init).fit(X[p])
        assert adjusted_rand_score(ref.labels_, ours.labels_) == 1.0
        assert ours.inertia_ == pytest.approx(ref.inertia_, rel=1e-2)
        assert ours.n_iter_ == ref.n_iter_


def test_kmeans_plus_plus_follows_tslearn_random_stream(responses):
    X, _ = responses
    ref = TimeSeriesKMeans(n_clusters=3, metric="softdtw", max_iter=3, random_state=7).fit(X[2])
    ours = SoftDTWKMeans(n_clusters=3, max_iter=3, random_state=7).fit(X[2])
    assert adjusted_rand_score(ref.labels_, ours.labels_) == 1.0
    np.testing.assert_allclose(ours.cluster_centers_, ref.cluster_centers_, rtol=0, atol=1e-8)
    assert ours.inertia_ == pytest.approx(ref.inertia_, rel=1e-9)


def test_batch_gives_each_problem_its_result_alone(responses):
    X, _ = responses
    batch = SoftDTWKMeans(n_clusters=3, max_iter=4, random_state=[0, 1, 2, 3]).fit_batch(X)
    assert batch.labels_.shape == (4, 30) and batch.cluster_centers_.shape == (4, 3, 50 // 10 * 6, 3)
    for p in range(4):
        alone = SoftDTWKMeans(n_clusters=3, max_iter=4, random_state=p).fit(X[p])
        assert np.array_equal(alone.labels_, batch.labels_[p])
        np.testing.assert_allclose(alone.cluster_centers_, batch.cluster_centers_[p], rtol=0, atol=1e-10)
        assert alone.inertia_ == pytest.approx(batch.inertia_[p], rel=1e-12)
        assert alone.n_iter_ == batch.n_iter_[p]
    np.testing.assert_array_equal(batch.predict(X), batch.labels_)


def test_empty_cluster_restarts_like_tslearn():
    """Two tight groups and k = 3 from centers that leave cluster 2 empty: every attempt fails,
    as in tslearn, which then keeps no fitted inertia."""
    rng = np.random.default_rng(4)
    X = np.concatenate([rng.normal(0, 0.01, (5, 8, 1)), rng.normal(5, 0.01, (5, 8, 1))])
    init = np.stack([X[0], X[5], X[5] + 100.0])
    ours = SoftDTWKMeans(n_clusters=3, max_iter=5, init=init).fit(X)
    ref = TimeSeriesKMeans(n_clusters=3, metric="softdtw", max_iter=5, init=init).fit(X)
    assert ours.inertia_ == np.inf and not np.isfinite(ref.inertia_)
    # with k-means++ the same data clusters into its two groups for k = 2
    two = SoftDTWKMeans(n_clusters=2, max_iter=5, random_state=0).fit(X)
    assert adjusted_rand_score(two.labels_, [0] * 5 + [1] * 5) == 1.0


def test_empty_cluster_after_the_last_assignment_raises_like_tslearn():
    """One Lloyd round leaves every cluster a member, but the final assignment with the updated
    centers empties one (a case found by search, seed 191): tslearn's fit raises, so does ours;
    fit_batch raises for no problem and marks it."""
    rng = np.random.default_rng(191)
    X, init = rng.normal(0, 1, (8, 4, 1)), rng.normal(0, 1.5, (3, 4, 1))
    with pytest.raises(TslearnEmptyClusterError):
        TimeSeriesKMeans(n_clusters=3, metric="softdtw", max_iter=1, init=init).fit(X)
    ours = SoftDTWKMeans(n_clusters=3, max_iter=1, init=init)
    with pytest.raises(EmptyClusterError, match=r"left cluster\(s\) \[\d\] empty"):
        ours.fit(X)
    assert len(set(ours.labels_.tolist())) == 2  # the attributes are set, as tslearn's are
    batch = SoftDTWKMeans(n_clusters=3, max_iter=1, init=np.stack([init, init])).fit_batch(np.stack([X, X]))
    assert batch.empty_cluster_.tolist() == [True, True]
    np.testing.assert_array_equal(batch.labels_[0], ours.labels_)


def test_initial_centers_of_another_length_keep_it_like_tslearn(responses):
    X, _ = responses
    init = X[0, [0, 10, 20], :20]  # 20 samples for series of 30
    ref = TimeSeriesKMeans(n_clusters=3, metric="softdtw", max_iter=3, init=init).fit(X[0])
    ours = SoftDTWKMeans(n_clusters=3, max_iter=3, init=init).fit(X[0])
    assert ours.cluster_centers_.shape == ref.cluster_centers_.shape == (3, 20, 3)
    assert adjusted_rand_score(ref.labels_, ours.labels_) == 1.0
    np.testing.assert_allclose(ours.cluster_centers_, ref.cluster_centers_, rtol=0, atol=1e-8)


@pytest.mark.slow
def test_trace_against_tslearn():
    X, _, _, _ = CachedDatasets().load_dataset("Trace")
    X = X[:40]
    init = X[[0, 1, 2, 3]]
    ref = TimeSeriesKMeans(n_clusters=4, metric="softdtw", max_iter=3, init=init).fit(X)
    ours = SoftDTWKMeans(n_clusters=4, max_iter=3, init=init).fit(X)
    assert adjusted_rand_score(ref.labels_, ours.labels_) >= 0.95
    assert ours.inertia_ == pytest.approx(ref.inertia_, rel=1e-2)


def test_bad_input_and_api():
    X = np.zeros((6, 5, 2))
    with pytest.raises(ValueError, match="n_clusters must be in 1..6"):
        SoftDTWKMeans(n_clusters=7).fit(X)
    with pytest.raises(ValueError, match=r"shape \(n_ts, sz, d\)"):
        SoftDTWKMeans().fit(np.zeros((6, 5)))
    bad = X.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        SoftDTWKMeans(n_clusters=2).fit(bad)
    with pytest.raises(ValueError, match="init must be 'k-means\\+\\+' or an array"):
        SoftDTWKMeans(n_clusters=2, init="random").fit(X)
    with pytest.raises(RuntimeError, match="not fitted"):
        SoftDTWKMeans().predict(X)
    with pytest.raises(ValueError, match="random_state has 2 entries for 3 problems"):
        SoftDTWKMeans(n_clusters=2, random_state=[1, 2]).fit_batch(np.zeros((3, 6, 5, 2)))


def test_the_kmeans_is_a_scikit_learn_estimator(responses):
    model = SoftDTWKMeans(n_clusters=3, gamma=0.5, random_state=4)
    twin = clone(model)
    assert twin.get_params() == model.get_params() and twin is not model
    assert repr(model) == "SoftDTWKMeans(gamma=0.5, random_state=4)"
    assert model.set_params(max_iter=5).max_iter == 5
    X = responses[0][0]
    labels = model.fit_predict(X)
    np.testing.assert_array_equal(labels, twin.set_params(max_iter=5).fit(X).labels_)
    assert is_clusterer(model)
