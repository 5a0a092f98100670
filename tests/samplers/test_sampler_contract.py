"""One contract for every registered sampler, single and grouped."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from perdpp import samplers
from perdpp.samplers.batch import Batch

NAMES = samplers.available()
PRIORITISED = {"per", "per_dpp", "per_laber", "per_rank"}  # the rules that store priorities from TD errors
#: Rules whose weights may exceed 1: LaBER's mean(p) / p_i (unbiased, not max-normalised), per_dpp's inclusion.
UNNORMALISED = {"laber", "per_laber", "per_dpp"}
OBS = (2, 3)
DTYPES = {
    "indices": np.int64,
    "weights": np.float32,
    "obs": np.float32,
    "actions": np.int64,
    "rewards": np.float32,
    "next_obs": np.float32,
    "terminated": np.bool_,
    "steps": np.int32,
    "generations": np.int64,
}


def td_fn(cand: Batch) -> np.ndarray:
    return np.abs(cand.rewards).astype(np.float64)


def transitions(n, seed):
    rng = np.random.default_rng(seed)
    return (
        rng.normal(size=(n,) + OBS),
        rng.integers(0, 5, n),
        rng.normal(size=n),
        rng.normal(size=(n,) + OBS),
        rng.random(n) < 0.2,
        rng.integers(1, 4, n),
    )


def check_batch(b: Batch, lead: tuple[int, ...], size_limit, name: str = ""):
    for f in dataclasses.fields(Batch):
        arr = getattr(b, f.name)
        assert arr.dtype == DTYPES[f.name], f.name
        extra = OBS if f.name in ("obs", "next_obs") else ()
        assert arr.shape == lead + extra, f.name
    assert np.all(b.indices >= 0) and np.all(b.indices < size_limit)
    assert np.all(b.weights > 0) and np.all(np.isfinite(b.weights))
    if name not in UNNORMALISED:
        assert np.all(b.weights <= 1.0 + 1e-6)
    assert np.all(b.steps >= 1)


@pytest.mark.parametrize("name", NAMES)
def test_single_buffer_contract(name):
    buf = samplers.make(name, 97, OBS, seed=11)
    obs, act, rew, nobs, term, steps = transitions(150, 0)  # wraps the ring
    buf.add(obs[0], act[0], rew[0], nobs[0], term[0], steps=steps[0])  # one transition
    buf.add(obs[1:], act[1:], rew[1:], nobs[1:], term[1:], steps=steps[1:])
    assert len(buf) == 97 and buf.capacity == 97
    b = buf.sample(20, td_fn=td_fn)
    check_batch(b, (20,), 97, name)
    # The data really is the stored transition (slot = position in the ring).
    slot_to_row = {int(s): r for r, s in enumerate(np.arange(150) % 97)}
    for k, slot in enumerate(b.indices):
        r = slot_to_row[int(slot)]
        np.testing.assert_array_equal(b.obs[k], obs[r].astype(np.float32))
        np.testing.assert_array_equal(b.next_obs[k], nobs[r].astype(np.float32))
        assert b.actions[k] == act[r] and b.steps[k] == steps[r] and b.terminated[k] == term[r]
        assert b.rewards[k] == np.float32(rew[r])
    assert buf.update_priorities(b, np.abs(b.rewards) + 0.1) == (20 if name in PRIORITISED else 0)
    assert isinstance(buf.stats(), dict) and buf.stats()["samples"] == 1
    # Slots written since the batch was drawn keep the priority of their new transition.
    slots = buf.add(*transitions(5, 1)[:5], steps=1)
    stale = int(np.isin(b.indices, slots).sum())
    assert stale > 0 or name not in ("per", "per_dpp")  # this seed's draw meets the overwritten slots there
    assert buf.update_priorities(b, np.abs(b.rewards) + 0.1) == (20 - stale if name in PRIORITISED else 0)


@pytest.mark.parametrize("name", NAMES)
def test_seeding_reproducible(name):
    def run(seed):
        buf = samplers.make(name, 64, OBS, seed=seed)
        obs, act, rew, nobs, term, steps = transitions(60, 1)
        buf.add(obs, act, rew, nobs, term, steps)
        out = []
        for _ in range(3):
            b = buf.sample(8, td_fn=td_fn)
            buf.update_priorities(b, np.abs(b.rewards) + 0.5)
            out.append(b.indices.copy())
        return np.concatenate(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


@pytest.mark.parametrize("name", NAMES)
def test_group_equals_independent_buffers(name):
    seeds = [5, 6, 7]
    group = samplers.make_group(name, 3, 50, OBS, seeds=seeds)
    singles = [samplers.make(name, 50, OBS, seed=s) for s in seeds]
    obs, act, rew, nobs, term, steps = transitions(120, 2)
    owner = np.random.default_rng(0).integers(0, 3, 120)
    owner[:3] = [0, 1, 2]
    for lo, hi in ((0, 40), (40, 120)):  # uneven per-group adds, as elastic segments close
        sl = slice(lo, hi)
        group.add(owner[sl], obs[sl], act[sl], rew[sl], nobs[sl], term[sl], steps[sl])
        for s, single in enumerate(singles):
            m = owner[sl] == s
            if m.any():
                single.add(obs[sl][m], act[sl][m], rew[sl][m], nobs[sl][m], term[sl][m], steps[sl][m])
    np.testing.assert_array_equal(group.sizes(), [len(b) for b in singles])
    for _ in range(3):
        gb = group.sample(6, td_fn=lambda c: np.abs(c.rewards).astype(np.float64))
        check_batch(gb, (3, 6), 50, name)
        for s, single in enumerate(singles):
            sb = single.sample(6, td_fn=td_fn)
            for f in dataclasses.fields(Batch):
                np.testing.assert_array_equal(getattr(gb, f.name)[s], getattr(sb, f.name), err_msg=f.name)
            single.update_priorities(sb, np.abs(sb.rewards) + 0.3)
        group.update_priorities(gb, np.abs(gb.rewards) + 0.3)
    for key, value in group.stats().items():
        for s, single in enumerate(singles):
            want = single.stats()[key]
            got = value[s] if isinstance(value, np.ndarray) else value
            if key == "refreshed":
                got = value // 3
            assert got == pytest.approx(want), key


@pytest.mark.parametrize("name", NAMES)
def test_empty_and_bad_batch_size(name):
    buf = samplers.make(name, 10, OBS, seed=0)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(2, td_fn=td_fn)
    buf.add(*transitions(5, 0))
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="batch_size"):
            buf.sample(bad, td_fn=td_fn)


@pytest.mark.parametrize("name", NAMES)
def test_params_enumerable_and_validated(name):
    cls = samplers.get(name)
    defaults = samplers.param_defaults(name)
    assert defaults == {f.name: f.default for f in dataclasses.fields(cls.Params)}
    docs = "".join(k.__doc__ or "" for k in cls.Params.__mro__)
    assert cls.__doc__ and all(f"{p}:" in docs for p in defaults), "each parameter documented"
    with pytest.raises(ValueError, match="valid"):
        samplers.make(name, 10, OBS, not_a_param=1)


@pytest.mark.parametrize("name", NAMES)
def test_all_samplers_reject_bad_td(name):
    buf = samplers.make(name, 10, OBS, seed=0)
    buf.add(*transitions(10, 0))
    b = buf.sample(4, td_fn=td_fn)
    with pytest.raises(ValueError, match="td_errors"):
        buf.update_priorities(b, np.array([1.0, np.nan, 1.0, 1.0]))


def test_registry_errors_and_defaults():
    assert NAMES[:4] == ["dpp", "per", "per_dpp", "uniform"] or set(["dpp", "per", "per_dpp", "uniform"]) <= set(NAMES)
    with pytest.raises(ValueError, match="valid: .*per_dpp"):
        samplers.make("nope", 10, 3)
    assert samplers.param_defaults("per") == {
        "alpha": 0.6,
        "beta0": 0.4,
        "beta_steps": 50_000,
        "eps": 1e-6,
        "weight_norm": "buffer",
    }
    pd = samplers.param_defaults("per_dpp")
    assert pd["candidate_multiple"] == 4 and pd["refresh"] == "candidates" and pd["kernel"] == "diversity"
    assert pd["bandwidth"] == 0.0  # the median heuristic


@pytest.mark.parametrize(
    "param,value",
    [
        ("alpha", -0.1),
        ("beta0", 1.5),
        ("beta0", -0.1),
        ("beta_steps", 0),
        ("eps", -1.0),
        ("eps", np.nan),
        ("weight_norm", "max"),
        ("candidate_multiple", 0),
        ("candidate_multiple", 1.5),
        ("refresh", "all"),
        ("kernel", "rbf"),
        ("bandwidth", np.inf),
        ("bandwidth", -1.0),
        ("map_eps", -1.0),
    ],
)
def test_bad_values_name_the_parameter(param, value):
    with pytest.raises(ValueError, match=param):
        samplers.make("per_dpp", 10, 3, **{param: value})


def test_bad_construction():
    with pytest.raises(ValueError, match="capacity"):
        samplers.make("per", 0, 3)
    with pytest.raises(ValueError, match="seeds"):
        samplers.make_group("per", 2, 10, 3, seeds=[1])
    with pytest.raises(ValueError, match="num_groups"):
        samplers.make_group("per", 0, 10, 3, seeds=[])


def test_entry_point_registration(monkeypatch):
    import perdpp.samplers.registry as reg
    from perdpp.samplers.uniform import UniformSampler

    class FakeEP:
        name = "third_party"

        def load(self):
            return type("ThirdParty", (UniformSampler,), {})

    monkeypatch.setattr(reg, "_entry_points_loaded", False)
    monkeypatch.setattr(reg, "entry_points", lambda group: [FakeEP()] if group == reg.ENTRY_POINT_GROUP else [])
    monkeypatch.setattr(reg, "_REGISTRY", dict(reg._REGISTRY))
    assert "third_party" in samplers.available()
    buf = samplers.make("third_party", 5, 2)
    buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False)
    assert buf.sample(2).indices.tolist() == [0, 0]


def test_add_validation_is_atomic():
    buf = samplers.make("per", 10, 2)
    obs = np.zeros((3, 2))
    obs[2, 1] = np.nan
    with pytest.raises(ValueError, match="obs"):
        buf.add(obs, np.zeros(3, int), np.zeros(3), np.zeros((3, 2)), np.zeros(3, bool))
    assert len(buf) == 0
    with pytest.raises(ValueError, match="reward"):
        buf.add(np.zeros(2), 0, np.inf, np.zeros(2), False)
    with pytest.raises(ValueError, match="steps"):
        buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False, steps=0)
    with pytest.raises(ValueError, match="shape"):
        buf.add(np.zeros(3), 0, 0.0, np.zeros(3), False)
    g = samplers.make_group("per", 2, 10, 2, seeds=[0, 1])
    with pytest.raises(ValueError, match="group"):
        g.add(np.array([2]), np.zeros((1, 2)), np.zeros(1, int), np.zeros(1), np.zeros((1, 2)), np.zeros(1, bool))


def test_ring_generations_count_writes():
    buf = samplers.make("uniform", 3, 1)
    for i in range(7):
        buf.add(np.array([float(i)]), 0, 0.0, np.array([0.0]), False)
    b = buf.storage.gather(np.array([[0, 1, 2]])).group(0)
    np.testing.assert_array_equal(b.obs[:, 0], [6.0, 4.0, 5.0])
    np.testing.assert_array_equal(b.generations, [3, 2, 2])
