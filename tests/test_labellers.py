"""The environment's clusterers: the incremental one against the exact one (tslearn's k-means)."""

import dataclasses

import numpy as np
import pytest
import torch

from vecsim.episodes.core import DeployerCore
from vecsim.episodes.labellers import IncrementalClusterer
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario
from vecsim.softdtw.metric import cdist_soft_dtw


def scenario(mode, name="speed", dtype="float32"):
    base = load_scenario(name)
    return dataclasses.replace(base, classifier=dataclasses.replace(base.classifier, mode=mode, dtype=dtype))


def episode_f1(core, actions):
    core.reset()
    out = []
    for a in actions:
        core.advance(a)
        out.append(core.classify())
    return np.array(out)


def random_actions(num_envs, slots, seed):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(num_envs, 13, generator=g, dtype=torch.float64) for _ in range(slots)]


def test_warm_starts_keep_every_cluster_and_labels_are_the_nearest_centers(deployer):
    core = DeployerCore(deployer, scenario("incremental"), 6, seed=2)
    assert isinstance(core.clusterer, IncrementalClusterer)
    core.reset()
    for a in random_actions(6, 6, seed=1):
        core.advance(a)
        core.classify()
        for e, series in enumerate(core.series()):
            labels, centers = core.clusterer.state[e]
            assert centers.shape[1] == series.shape[1]  # the centers grew with the series
            assert len(set(labels.tolist())) == core.n_configs  # no empty cluster is carried
            nearest = cdist_soft_dtw(series, centers, core.scenario.classifier.gamma).argmin(-1)
            assert torch.equal(nearest, labels)


def test_a_reset_starts_from_scratch_as_the_exact_mode(deployer):
    """After a reset the first clustering is the exact one, drawn from the environment's stream."""
    from vecsim.episodes.labellers import KMeansClusterer

    def stream(snapshot, e):  # environment e's k-means stream, as the core holds it now
        rs = np.random.RandomState()
        rs.set_state(("MT19937", snapshot["kmeans_keys"][e].numpy().astype(np.uint32),
                      int(snapshot["kmeans_pos"][e]), int(snapshot["kmeans_has_gauss"][e]),
                      float(snapshot["kmeans_cached"][e])))  # fmt: skip
        return rs

    actions = random_actions(4, 3, seed=5)
    core = DeployerCore(deployer, scenario("incremental"), 4, seed=3)
    episode_f1(core, actions)
    core.reset(torch.tensor([True, False, True, False]))
    assert sorted(core.clusterer.state) == [1, 3]
    core.advance(actions[0])
    streams = [stream(core.snapshot(), e) for e in range(4)]
    exact = KMeansClusterer(core.scenario.classifier).labels(
        torch.stack([core.series(0), core.series(2)]), [0, 2], core.n_configs, [streams[0], streams[2]]
    )
    core.classify()
    for row, e in enumerate((0, 2)):
        np.testing.assert_array_equal(core.clusterer.state[e][0].numpy(), exact[row])


def test_batched_equals_one_by_one_and_seeds_replay(deployer):
    actions = random_actions(3, 4, seed=7)
    batch = episode_f1(DeployerCore(deployer, scenario("incremental"), 3, seed=4), actions)
    again = episode_f1(DeployerCore(deployer, scenario("incremental"), 3, seed=4), actions)
    np.testing.assert_array_equal(batch, again)
    for e in range(3):
        alone = DeployerCore(deployer, scenario("incremental"), 1, seed=4, first_env=e)
        np.testing.assert_array_equal(episode_f1(alone, [a[e : e + 1] for a in actions])[:, 0], batch[:, e])


@pytest.mark.parametrize(
    "manifest, name, num_envs", [("deployer", "speed", 8), ("deployer", "fuel", 8), ("deployer6", "speed", 3)]
)
def test_incremental_agrees_with_exact_at_least_as_often_as_exact_with_itself(manifest, name, num_envs):
    """The exact reward is itself random through its k-means++ start: the incremental F1 (float32,
    the shipped default) must agree with the exact one (float64) per step at least as often as the
    exact F1 under another k-means seed does."""
    manifest = load_manifest(manifest)
    width = manifest.n_thrusters + manifest.n_wheels + 3
    g = torch.Generator().manual_seed(11)
    actions = [torch.rand(num_envs, width, generator=g, dtype=torch.float64) for _ in range(6)]
    exact = episode_f1(DeployerCore(manifest, scenario("exact", name, "float64"), num_envs, seed=0), actions)
    inc = episode_f1(DeployerCore(manifest, scenario("incremental", name), num_envs, seed=0), actions)
    other = DeployerCore(manifest, scenario("exact", name, "float64"), num_envs, seed=0)
    state, seed99 = (
        other.snapshot(),
        DeployerCore(manifest, scenario("exact", name), num_envs, seed=99).snapshot(),
    )
    other.restore(state | {k: v for k, v in seed99.items() if k.startswith("kmeans_")})  # other k-means seeds
    floor = episode_f1(other, actions)
    agree, noise = np.mean(np.isclose(inc, exact)), np.mean(np.isclose(floor, exact))
    # the mean absolute F1 differences are reported, not bounded: the incremental F1 runs higher
    # than the exact one on deployer6 (docs/MODEL.md), which widens its difference
    assert agree >= noise, (agree, noise, np.abs(inc - exact).mean(), np.abs(floor - exact).mean())


def test_float32_reward_holds_the_float64_answer(deployer):
    """The reward's soft-DTW in float32 gives the float64 F1 on (nearly) every step."""
    actions = random_actions(8, 6, seed=13)
    f64 = episode_f1(DeployerCore(deployer, scenario("exact", "speed", "float64"), 8, seed=1), actions)
    f32 = episode_f1(DeployerCore(deployer, scenario("exact", "speed", "float32"), 8, seed=1), actions)
    assert np.isclose(f32, f64).mean() >= 0.95 and np.abs(f32 - f64).mean() < 0.01
