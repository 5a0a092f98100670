"""The elastic segmenter on scripted label sequences, the noise rules, and the cluster bank."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.agents.discount import gamma_powers
from perdpp.agents.elastic import ClusterBank, Segmenter, same_cluster

from sklearn_stable import sklearn_labels

G = 0.9


def run(
    rule: str, same_seq: list[bool], *, max_d: int = 16, term_at: int | None = None, trunc_at: int | None = None
) -> list[tuple[int, int, float, int, bool]]:
    """Drive one seed through len(same_seq) steps with obs = step index and reward = step + 1.

    Returns stored segments as (start obs, action, R, next obs, terminated); the next obs
    of step t is t + 1.
    """
    seg = Segmenter(1, obs_dim=1, feat_dim=1, gamma=G, rule=rule, max_d=max_d)
    out = []
    for t, same in enumerate(same_seq):
        seg.open(np.array([[t]], np.float32), np.array([t % 8]), np.zeros((1, 1), np.float32))
        rows = seg.advance(
            np.array([t + 1.0]),
            np.array([[t + 1]], np.float32),
            np.array([t == term_at]),
            np.array([t == trunc_at]),
            np.array([same]),
        )
        if rows is not None:
            out.append(
                (
                    int(rows.obs[0, 0]),
                    int(rows.actions[0]),
                    float(rows.rewards[0]),
                    int(rows.next_obs[0, 0]),
                    bool(rows.terminated[0]),
                    int(rows.steps[0]),
                )
            )
    return out


def disc(rewards: list[float]) -> float:
    return float(sum(G**i * r for i, r in enumerate(rewards)))


def test_table_rule_same_stores_different_extends() -> None:
    # steps 0,1 different (extend), step 2 same -> store s0..s3 with 3 rewards; step 3 same -> 1-step.
    out = run("table", [False, False, True, True])
    assert [(o, n, k) for o, _, _, n, _, k in out] == [(0, 3, 3), (3, 4, 1)]
    assert out[0][2] == pytest.approx(disc([1, 2, 3]))
    assert out[1][2] == pytest.approx(4.0)
    assert out[0][1] == 0 and out[1][1] == 3  # the segment start's action


def test_section_rule_same_extends_different_stores() -> None:
    out = run("section", [True, True, False, False])
    assert [(o, n, k) for o, _, _, n, _, k in out] == [(0, 3, 3), (3, 4, 1)]
    assert out[0][2] == pytest.approx(disc([1, 2, 3]))


def test_cap_stores_full_segment_bootstrapped() -> None:
    out = run("table", [False] * 7, max_d=3)
    assert [(o, n, k, term) for o, _, _, n, term, k in out] == [(0, 3, 3, False), (3, 6, 3, False)]


def test_terminal_flush_does_not_bootstrap() -> None:
    out = run("table", [False] * 5, term_at=3)
    assert out == [(0, 0, pytest.approx(disc([1, 2, 3, 4])), 4, True, 4)]


def test_truncated_flush_bootstraps() -> None:
    out = run("table", [False] * 5, trunc_at=2)
    assert out == [(0, 0, pytest.approx(disc([1, 2, 3])), 3, False, 3)]
    # A flush happens whatever the label says (same would also close; different would not).
    assert run("section", [True] * 5, trunc_at=1)[0][3:] == (2, False, 2)


def test_segments_per_seed_are_independent() -> None:
    seg = Segmenter(2, obs_dim=1, feat_dim=1, gamma=G, rule="table", max_d=16)
    closed = []
    for t, same in enumerate([[False, True], [True, True]]):
        seg.open(np.full((2, 1), t, np.float32), np.zeros(2, np.int64), np.zeros((2, 1), np.float32))
        rows = seg.advance(
            np.ones(2), np.full((2, 1), t + 1, np.float32), np.zeros(2, bool), np.zeros(2, bool), np.array(same)
        )
        closed.append(list(zip(rows.groups.tolist(), rows.steps.tolist())))
    assert closed == [[(1, 1)], [(0, 2), (1, 1)]]


def test_noise_rules() -> None:
    la = np.array([3, -1, -1, -1, 2])
    lb = np.array([3, -1, -1, 4, 3])
    na = np.array([10, 5, 5, 7, 1])
    nb = np.array([11, 5, 6, 2, 0])
    assert same_cluster(la, lb, "same").tolist() == [True, True, True, False, False]
    assert same_cluster(la, lb, "different").tolist() == [True, False, False, False, False]
    assert same_cluster(la, lb, "own-cluster", na, nb).tolist() == [True, True, False, False, False]
    with pytest.raises(ValueError, match="noise"):
        same_cluster(la, lb, "sometimes")


def test_noise_rule_decides_early_step_length() -> None:
    # On an all-noise start (no fit yet) the table rule extends under "different" and stores under "same".
    labels = np.full(6, -1)
    diff = same_cluster(labels, labels, "different")
    assert run("table", diff.tolist(), max_d=4)[0][5] == 4
    assert {k for *_, k in run("table", same_cluster(labels, labels, "same").tolist())} == {1}


def test_cluster_bank_labels_two_blobs() -> None:
    rng = np.random.default_rng(0)
    bank = ClusterBank(2, 2, bank_size=64, min_cluster_size=5, refit_every=64)
    a, b = np.array([0.0, 0.0]), np.array([10.0, 10.0])
    # Before any fit every label is noise.
    assert (bank.labels(torch.zeros(2, 1, 2))[0] == -1).all()
    for t in range(64):
        centre = a if t % 2 == 0 else b
        pts = np.stack([centre + rng.normal(scale=0.1, size=2), centre + rng.normal(scale=0.1, size=2)])
        bank.push(torch.tensor(pts, dtype=torch.float32))
    assert bank.fits == 1
    q = torch.tensor([[[0.1, 0.0], [0.0, 0.2], [9.9, 10.0]]] * 2)
    labels, nearest = bank.labels(q)
    for s in range(2):
        assert labels[s, 0] == labels[s, 1] != labels[s, 2]
        assert labels[s, 0] >= 0 and labels[s, 2] >= 0
    assert nearest.shape == (2, 3)


def test_cluster_bank_refit_schedule_and_ring() -> None:
    bank = ClusterBank(1, 3, bank_size=16, min_cluster_size=3, refit_every=5)
    for t in range(23):
        bank.push(torch.full((1, 3), float(t % 4)))
    assert bank.fits == 4 and bank.count == 16
    assert bank.fit_points.shape == (1, 16, 3)


def test_cluster_bank_labels_equal_plain_hdbscan() -> None:
    """A refit labels exactly as a plain HDBSCAN fit_predict of the bank (its edge sort stable)."""

    rng = np.random.default_rng(3)
    bank = ClusterBank(3, 8, bank_size=128, min_cluster_size=5, refit_every=128)
    for t in range(128):
        centre = (t % 3) * 2.0
        bank.push(torch.tensor(rng.normal(loc=centre, scale=0.5, size=(3, 8)), dtype=torch.float32))
    for s in range(3):
        ref = sklearn_labels(bank.fit_points[s].numpy().astype(np.float64), 5, None)
        assert np.array_equal(bank.fit_labels[s].numpy(), ref)


def test_training_refits_label_as_sklearn(monkeypatch: pytest.MonkeyPatch) -> None:
    """Inside a short pded run (duplicate-heavy banks before and after learning starts, PER-DPP
    replay), every refit's labels equal sklearn's HDBSCAN on the same banks, the fits of the full
    bank from core distances updated between fits."""
    from perdpp import agents
    from perdpp.agents import elastic

    port = elastic.cluster_labels
    fits = []

    def checked(
        banks: np.ndarray,
        min_cluster_size: int,
        min_samples: int | None,
        dist: np.ndarray | None = None,
        core: np.ndarray | None = None,
    ) -> np.ndarray:
        assert dist is not None and core is not None  # the bank's kept distances and core distances
        got = port(banks, min_cluster_size, min_samples, dist, core)
        ref = np.stack([sklearn_labels(b, min_cluster_size, min_samples) for b in banks])
        np.testing.assert_array_equal(got, ref)
        fits.append(banks.shape[1])
        return got

    monkeypatch.setattr(elastic, "cluster_labels", checked)
    cfg = agents.build(
        "pded",
        overrides={
            "env.map": "map2",
            "train.epochs": 1,
            "train.epoch_steps": 300,
            "agent.learning_starts": 50,
            "elastic.bank_size": 128,
        },
    )
    agents.train(cfg, [0, 1])
    assert len(fits) == 30 and max(fits) == 128


@settings(max_examples=60, deadline=None)
@given(
    rule=st.sampled_from(["table", "section"]),
    max_d=st.integers(1, 6),
    steps=st.lists(
        st.tuples(st.booleans(), st.sampled_from(["go", "go", "go", "term", "trunc"])), min_size=1, max_size=40
    ),
)
def test_segments_tile_the_trajectory_with_exact_returns(rule: str, max_d: int, steps: list) -> None:
    """Every env step lands in exactly one stored segment, whose return, length, bootstrap flag and end
    state are recomputed here from the raw trajectory alone (what a bookkeeping bug would break)."""
    seg = Segmenter(1, obs_dim=1, feat_dim=1, gamma=G, rule=rule, max_d=max_d)
    rewards = [float((7 * t) % 5 - 2) for t in range(len(steps))]
    stored: list[tuple[int, int, float, int, bool]] = []
    for t, (same, event) in enumerate(steps):
        seg.open(np.array([[t]], np.float32), np.array([t % 8]), np.zeros((1, 1), np.float32))
        rows = seg.advance(
            np.array([rewards[t]]),
            np.array([[t + 1]], np.float32),
            np.array([event == "term"]),
            np.array([event == "trunc"]),
            np.array([same]),
        )
        if rows is not None:
            stored.append(
                (
                    int(rows.obs[0, 0]),
                    int(rows.steps[0]),
                    float(rows.rewards[0]),
                    int(rows.next_obs[0, 0]),
                    bool(rows.terminated[0]),
                )
            )
    covered = []
    for start, k, ret, nxt, term in stored:
        assert 1 <= k <= max_d and nxt == start + k  # s' is the state k env steps after the start
        assert ret == pytest.approx(disc(rewards[start : start + k]), rel=1e-6, abs=1e-5)  # gamma**i r_{t+i}
        assert term == (steps[start + k - 1][1] == "term")  # only a terminal step drops the bootstrap
        inner = [e for _, e in steps[start : start + k - 1]]
        assert "term" not in inner and "trunc" not in inner  # no segment runs across an episode end
        covered += range(start, start + k)
    last_end = covered[-1] + 1 if covered else 0
    assert covered == list(range(last_end))  # no gap, no overlap
    assert int(seg.k[0]) == len(steps) - last_end  # the rest is the open segment


class _NumpySegmenter:
    """The segment bookkeeping as numpy expressions, the reference the segmenter's kernel is held to."""

    def __init__(self, seg: Segmenter) -> None:
        self.seg = seg
        self.k = seg.k.copy()
        self.ret = seg.ret.copy()

    def advance(self, rewards, next_obs, terminated, truncated, same):
        self.ret += gamma_powers(self.seg.gamma, self.seg.max_d + 1)[self.k] * rewards
        self.k += 1
        close = (same if self.seg.rule == "table" else ~same) | terminated | truncated | (self.k >= self.seg.max_d)
        idx = np.flatnonzero(close)
        out = (
            idx,
            self.seg.start_obs[idx].copy(),
            self.seg.start_act[idx].copy(),
            self.ret[idx].astype(np.float32),
            np.asarray(next_obs[idx], np.float32),
            terminated[idx],
            self.k[idx].astype(np.int32),
        )
        self.k[idx] = 0
        self.ret[idx] = 0.0
        return out


@settings(deadline=None, max_examples=40)
@given(st.integers(1, 12), st.sampled_from(["table", "section"]), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_advance_equals_the_numpy_expressions_bit_for_bit(seeds: int, rule: str, max_d: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    seg = Segmenter(seeds, obs_dim=3, feat_dim=2, gamma=float(rng.uniform(0.5, 0.999)), rule=rule, max_d=max_d)
    ref = _NumpySegmenter(seg)
    for _ in range(30):
        seg.open(
            rng.standard_normal((seeds, 3)).astype(np.float32),
            rng.integers(0, 8, seeds),
            rng.standard_normal((seeds, 2)).astype(np.float32),
        )
        rewards = rng.standard_normal(seeds) * 3
        next_obs = rng.standard_normal((seeds, 3))
        term, trunc, same = (rng.random(seeds) < p for p in (0.1, 0.05, 0.4))
        want = ref.advance(rewards, next_obs, term, trunc, same)
        got = seg.advance(rewards, next_obs, term, trunc, same)
        if len(want[0]) == 0:
            assert got is None
            continue
        for g, w in zip((got.groups, got.obs, got.actions, got.rewards, got.next_obs, got.terminated, got.steps), want):
            assert g.dtype == w.dtype or g.dtype.kind == w.dtype.kind
            np.testing.assert_array_equal(g, w)
        np.testing.assert_array_equal(seg.ret.view(np.int64), ref.ret.view(np.int64))
        np.testing.assert_array_equal(seg.k, ref.k)
