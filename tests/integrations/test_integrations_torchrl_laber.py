"""``LaBERSampler`` and ``PERLaBERSampler`` against the real TorchRL and the suite's own rules."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, Sampler  # noqa: E402

from perdpp import samplers  # noqa: E402
from perdpp.integrations.torchrl import LaBERSampler, PERLaBERSampler  # noqa: E402

SAMPLERS = [pytest.param(LaBERSampler, id="laber"), pytest.param(PERLaBERSampler, id="per_laber")]


def _transitions(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=g)
    return TensorDict(
        {
            "observation": obs,
            "action": torch.nn.functional.one_hot(torch.randint(0, 3, (n,), generator=g), 3),
            "id": torch.arange(n),
            "next": {
                "observation": obs + 1,
                "reward": torch.randn(n, 1, generator=g),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        batch_size=[n],
    )


def _td(cand: TensorDict) -> torch.Tensor:
    """A fixed |TD| of the stored candidates: |reward| + (slot mod 7) / 10."""
    return cand["next", "reward"].reshape(-1).double().abs() + (cand["id"] % 7).double() / 10


def _buffer(sampler, capacity: int = 64, batch_size: int = 8) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), sampler=sampler, batch_size=batch_size)


@pytest.mark.parametrize("params", [{}, {"candidate_multiple": 2, "eps": 0.01}])
@pytest.mark.parametrize("cls", SAMPLERS)
def test_draws_equal_the_suites_own_sampler(cls, params: dict) -> None:
    sampler = cls(64, td_fn=_td, seed=9, **params)
    rb = _buffer(sampler)
    data = _transitions(50)
    rb.extend(data)
    own = samplers.make(cls.rule, 64, 4, seed=9, **params)
    own.add(
        data["observation"].numpy(),
        data["action"].argmax(-1).numpy(),
        data["next", "reward"].reshape(-1).numpy(),
        data["next", "observation"].numpy(),
        np.zeros(50, bool),
    )

    def own_td(b: samplers.Batch) -> np.ndarray:
        return np.abs(b.rewards.astype(np.float64)) + (b.indices % 7) / 10

    above_one = False
    for _ in range(6):
        batch = rb.sample()
        b = own.sample(8, td_fn=own_td)
        np.testing.assert_array_equal(batch["index"].numpy(), b.indices)
        np.testing.assert_array_equal(batch["id"].numpy(), b.indices)  # the rows are the sampled slots
        w = batch["priority_weight"].numpy()
        assert w.dtype == np.float32 and np.array_equal(w.view(np.uint32), b.weights.view(np.uint32))
        above_one |= bool(w.max() > 1.0)
        td = torch.linspace(0.2, 3.0, 8)
        batch.set("td_error", td)
        rb.update_tensordict_priority(batch)
        own.update_priorities(b, td.double().numpy())
    assert above_one  # LaBER's weights pass through unclipped
    if cls is PERLaBERSampler:
        np.testing.assert_array_equal(sampler.index.tree.sums, own.sampler.tree.sums)


def test_per_laber_sample_and_update_priority_round_trip() -> None:
    sampler = PERLaBERSampler(64, td_fn=_td, candidate_multiple=3, seed=1)
    assert isinstance(sampler, PrioritizedSampler)
    rb = _buffer(sampler)
    rb.extend(_transitions(30))
    batch = rb.sample()
    eps, alpha = sampler.params.eps, sampler.params.alpha
    cand_rows = sampler.index.candidate_rows
    assert cand_rows.shape == (8,) and sampler.index.refreshed == 24  # K = 3 x 8 candidates scored and stored
    # the batch's priorities are its candidates' fresh |TD|
    expect = (_td(batch).numpy() + eps) ** alpha
    np.testing.assert_allclose(sampler.index.priorities(batch["index"].numpy()), expect, rtol=1e-12)
    td = torch.linspace(0.5, 4.0, 8)
    batch.set("td_error", td)
    rb.update_tensordict_priority(batch)
    last = {int(i): float(v) for i, v in zip(batch["index"], td)}  # a slot drawn twice keeps its last value
    slots = np.array(sorted(last))
    np.testing.assert_allclose(
        sampler.index.priorities(slots), (np.array([last[i] for i in slots]) + eps) ** alpha, rtol=1e-6
    )
    rb.update_priority(torch.tensor([0, 1]), torch.tensor([9.0, 0.0]))
    np.testing.assert_allclose(sampler.index.priorities([0, 1]), [(9 + eps) ** alpha, eps**alpha])


def test_laber_keeps_no_priorities_and_validates_updates() -> None:
    sampler = LaBERSampler(64, td_fn=_td, seed=2)
    assert isinstance(sampler, Sampler) and not isinstance(sampler, PrioritizedSampler)
    rb = _buffer(sampler)
    rb.extend(_transitions(30))
    batch = rb.sample()
    batch.set("td_error", torch.rand(8))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither path warns
        rb.update_tensordict_priority(batch)  # TorchRL skips samplers that are not prioritized
        rb.update_priority(batch["index"], batch["td_error"])
    with pytest.raises(ValueError, match="finite and >= 0"):
        rb.update_priority(torch.tensor([1]), torch.tensor([-1.0]))
    with pytest.raises(ValueError, match="outside the filled part"):
        rb.update_priority(torch.tensor([40]), torch.tensor([1.0]))


@pytest.mark.parametrize("cls", SAMPLERS)
def test_state_round_trip_continues_identically(cls, tmp_path) -> None:
    def make() -> TensorDictReplayBuffer:
        return _buffer(cls(64, td_fn=_td, seed=0))

    a = make()
    a.extend(_transitions(40))
    a.update_priority(torch.arange(40), torch.rand(40, generator=torch.Generator().manual_seed(2)))
    a.sample()
    b = make()
    b.load_state_dict(a.state_dict())
    a.dumps(tmp_path / "rb")
    c = make()
    c.loads(tmp_path / "rb")
    d = pickle.loads(pickle.dumps(a._sampler))
    assert getattr(d, "td_fn", None) is None  # the learner's closure is not pickled
    d.set_td_fn(_td)
    for _ in range(3):
        ia = a.sample()
        ib, ic = b.sample(), c.sample()
        torch.testing.assert_close(ib["index"], ia["index"])
        torch.testing.assert_close(ic["index"], ia["index"])
        torch.testing.assert_close(ib["priority_weight"], ia["priority_weight"], rtol=0, atol=0)
        idx_d, info_d = d.sample(a.storage, 8)
        torch.testing.assert_close(idx_d, ia["index"])
    with pytest.raises(ValueError, match="state is of a"):
        (LaBERSampler if cls is PERLaBERSampler else PERLaBERSampler)(64).load_state_dict(a._sampler.state_dict())


@pytest.mark.parametrize("cls", SAMPLERS)
def test_missing_td_fn_is_one_clear_error(cls) -> None:
    rb = _buffer(cls(64, seed=0))
    rb.extend(_transitions(20))
    name = cls.__name__
    with pytest.raises(ValueError, match=rf"^{name} needs td_fn \(candidates tensordict -> \|TD\| \[K\]\).*set_td_fn"):
        rb.sample()
    rb._sampler.set_td_fn(lambda cand: torch.ones(3))
    with pytest.raises(ValueError, match="td_fn must return 32 values"):
        rb.sample()
    with pytest.raises(ValueError, match="unknown parameter.*'refresh'"):
        cls(10, refresh="chosen")
