"""F1 under the best cluster-to-configuration map: hand-made cases with known answers."""

import numpy as np
import pytest

from vecsim.softdtw.f1 import f1_best_permutation


def test_perfect_and_swapped_labels_score_one():
    true = np.array([0, 0, 1, 1, 2, 2])
    assert f1_best_permutation(true, true) == (1.0, pytest.approx([0, 1, 2]))
    f1, mapping = f1_best_permutation(np.array([2, 2, 0, 0, 1, 1]), true)
    assert f1 == 1.0 and list(mapping) == [1, 2, 0]  # cluster 0 is configuration 1, ...


def test_one_empty_cluster():
    """Clusters {0,1,2} -> 0 and {3,4,5} -> 1, none in cluster 2. Best map: cluster 0 -> class 0
    (F1 = 2*2/(3+2) = 0.8), cluster 1 -> class 2 (2*2/(3+2) = 0.8), cluster 2 -> class 1 (0): 1.6 / 3."""
    pred = np.array([0, 0, 0, 1, 1, 1])
    true = np.array([0, 0, 1, 1, 2, 2])
    f1, mapping = f1_best_permutation(pred, true, n_classes=3)
    assert f1 == pytest.approx(1.6 / 3)
    assert list(mapping) == [0, 2, 1]


def test_k8_exact_and_hungarian_agree_with_a_hand_count():
    """Eight configurations, two series each; cluster c holds class (c + 3) % 8 twice, except that
    clusters 0 and 1 swapped one series each."""
    true = np.repeat(np.arange(8), 2)
    pred = np.repeat((np.arange(8) - 3) % 8, 2)
    pred[[10, 12]] = pred[[12, 10]]  # one series of class 5 and one of class 6 swap clusters
    exact, map_exact = f1_best_permutation(pred, true, method="exact")
    hungarian, map_hungarian = f1_best_permutation(pred, true, method="hungarian")
    # six classes perfect (F1 = 1); classes 5 and 6 have 1 of 2 right in a cluster of 2: F1 = 0.5
    assert exact == pytest.approx((6 + 0.5 + 0.5) / 8) and hungarian == pytest.approx(exact)
    assert list(map_exact) == list(map_hungarian) == list((np.arange(8) + 3) % 8)


def test_batched_equals_one_by_one_and_bad_input():
    rng = np.random.default_rng(0)
    pred, true = rng.integers(0, 4, (6, 20)), rng.integers(0, 4, (6, 20))
    f1, mapping = f1_best_permutation(pred, true, n_classes=4)
    for p in range(6):
        single, single_map = f1_best_permutation(pred[p], true[p], n_classes=4)
        assert single == f1[p] and list(single_map) == list(mapping[p])
    with pytest.raises(ValueError, match="same shape"):
        f1_best_permutation(pred, true[:, :5])
    with pytest.raises(ValueError, match="must be integers"):
        f1_best_permutation(pred.astype(float), true)
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 3\)"):
        f1_best_permutation(pred, true, n_classes=3)
    with pytest.raises(ValueError, match="use 'hungarian'"):
        f1_best_permutation(np.arange(9), np.arange(9), method="exact")
