"""The TorchRL samplers keep TorchRL's conventions: writers that skip items, the empty-storage error, the
buffer's generator, ParameterScheduler on alpha and beta, and a clear refusal of max_priority_within_buffer."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.data.replay_buffers.scheduler import LinearScheduler  # noqa: E402
from torchrl.data.replay_buffers.writers import TensorDictMaxValueWriter  # noqa: E402

from perdpp.integrations.torchrl import (  # noqa: E402
    EmptyStorageError,
    LaBERSampler,
    PERDPPSampler,
    PERLaBERSampler,
    PERRankSampler,
    PERSampler,
)


def _td(n: int, seed: int = 0, **extra: torch.Tensor) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=g)
    return TensorDict(
        {
            "observation": obs,
            "action": torch.nn.functional.one_hot(torch.randint(0, 3, (n,), generator=g), 3),
            "next": {"observation": obs + 1, "reward": torch.randn(n, 1, generator=g)},
            **extra,
        },
        batch_size=[n],
    )


def _td_fn(td: TensorDict | list) -> torch.Tensor:
    if isinstance(td, list):  # a ListStorage gives the stored items as a list
        td = torch.stack(td)
    return td["next", "reward"].abs().reshape(-1) + 0.1


def _assert_same_state(a: object, b: object, where: str = "state") -> None:
    assert type(a) is type(b), where
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same_state(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_state(x, y, f"{where}[{i}]")
    elif isinstance(a, (np.ndarray, torch.Tensor)):
        assert np.array_equal(np.asarray(a), np.asarray(b)), where
    else:
        assert a == b, where


SAMPLERS = [
    pytest.param(lambda n: PERSampler(n, alpha=0.8, seed=0), id="per"),
    pytest.param(lambda n: PERRankSampler(n, seed=0), id="per_rank"),
    pytest.param(lambda n: PERDPPSampler(n, td_fn=_td_fn, seed=0), id="per_dpp"),
    pytest.param(lambda n: PERLaBERSampler(n, td_fn=_td_fn, seed=0), id="per_laber"),
    pytest.param(lambda n: LaBERSampler(n, td_fn=_td_fn, seed=0), id="laber"),
]


@pytest.mark.parametrize("make", SAMPLERS)
def test_a_writer_that_skips_items_does_not_break_the_sampler(make) -> None:  # noqa: ANN001
    # The case: capacity 3, rank key r; after [5, 6, 7] the writer keeps only 8 of [1, 8].
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(3), sampler=make(3), writer=TensorDictMaxValueWriter(rank_key="r"), batch_size=2
    )
    rb.extend(_td(3, r=torch.tensor([5.0, 6.0, 7.0])))
    rb.extend(_td(2, seed=1, r=torch.tensor([1.0, 8.0])))
    out = rb.sample()
    assert out.batch_size == torch.Size([2])
    assert set(out["r"].tolist()) <= {6.0, 7.0, 8.0}


@pytest.mark.parametrize("make", SAMPLERS)
def test_sampling_an_empty_storage_is_torchrls_runtime_error(make) -> None:  # noqa: ANN001
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), sampler=make(8), batch_size=2)
    with pytest.raises(RuntimeError, match="Cannot sample from an empty storage"):
        rb.sample()
    with pytest.raises(ValueError, match="empty"):  # and the suite's ValueError too
        rb.sample()
    assert issubclass(EmptyStorageError, RuntimeError) and issubclass(EmptyStorageError, ValueError)


@pytest.mark.parametrize("make", SAMPLERS)
def test_the_buffers_generator_drives_the_draws(make) -> None:  # noqa: ANN001
    def draws(gen_seed: int, sampler_seed_shift: int) -> list[list[int]]:
        sampler = make(32)
        sampler.index.rng = np.random.default_rng(1000 + sampler_seed_shift)  # the sampler's own seed differs
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(32),
            sampler=sampler,
            batch_size=6,
            generator=torch.Generator().manual_seed(gen_seed),
        )
        rb.extend(_td(32))
        return [rb.sample(return_info=True)[1]["index"].tolist() for _ in range(4)]

    assert draws(7, 0) == draws(7, 1)  # the same generator, whatever the sampler's own seed
    assert draws(7, 0) != draws(8, 0)


@pytest.mark.parametrize("make", [SAMPLERS[0], SAMPLERS[1], SAMPLERS[2], SAMPLERS[3]])
def test_parameter_scheduler_anneals_beta(make) -> None:  # noqa: ANN001
    sampler = make(16)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16), sampler=sampler, batch_size=4)
    rb.extend(_td(16))
    sched = LinearScheduler(rb.sampler, param_name="beta", final_value=1.0, num_steps=4)
    for _ in range(6):
        rb.sample()
        sched.step()
    assert sampler.beta == pytest.approx(1.0)
    _, info = rb.sample(return_info=True)
    assert sampler.index.beta == pytest.approx(1.0)


def test_setting_alpha_re_powers_the_stored_priorities_as_torchrl_does() -> None:
    sampler = PERSampler(8, alpha=0.5, eps=1e-6, seed=0)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), sampler=sampler, batch_size=4)
    rb.extend(_td(8))
    td = torch.tensor([0.1, 0.5, 1.0, 2.0, 3.0, 0.2, 0.3, 4.0], dtype=torch.float64)
    rb.update_priority(torch.arange(8), td)
    sampler.alpha = 1.5
    want = (td.numpy() + 1e-6) ** 1.5
    np.testing.assert_allclose(sampler.index.priorities(np.arange(8)), want, rtol=1e-12)
    fresh = PERSampler(8, alpha=1.5, eps=1e-6, seed=0)
    fresh.extend(torch.arange(8))
    fresh.update_priority(torch.arange(8), td)
    np.testing.assert_allclose(sampler.index.priorities(np.arange(8)), fresh.index.priorities(np.arange(8)), 1e-12)
    sched = LinearScheduler(sampler, param_name="alpha", final_value=0.5, num_steps=2)
    sched.step()
    sched.step()
    assert sampler.alpha == pytest.approx(0.5)
    state = sampler.state_dict()
    again = PERSampler(8, alpha=0.9, seed=0)
    again.load_state_dict(state)
    assert again.alpha == pytest.approx(0.5)


def test_alpha_from_zero_warns_that_priorities_wait_for_their_update() -> None:
    sampler = PERSampler(4, alpha=0.0, seed=0)
    sampler.extend(torch.arange(4))
    with pytest.warns(UserWarning, match="keep their value until they are next updated"):
        sampler.alpha = 0.6


def test_max_priority_within_buffer_is_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="max_priority_within_buffer=True is not supported"):
        PERSampler(8, max_priority_within_buffer=True)


@pytest.mark.parametrize("make", SAMPLERS)
def test_a_priority_for_a_slot_not_yet_written_is_refused_and_changes_nothing(make) -> None:  # noqa: ANN001
    # TorchRL's PrioritizedSampler takes update_priority on a slot before its write and lets the write's
    # default priority replace it; ours samples only written slots, so the update is refused in one line.
    sampler = make(8)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), sampler=sampler, batch_size=2)
    rb.extend(_td(3))
    before = sampler.state_dict()
    with pytest.raises(ValueError, match=r"slot 5 is outside the filled part of the buffer \[0, 3\): set a priority"):
        rb.update_priority(torch.tensor([1, 5]), torch.tensor([2.0, 9.0]))
    _assert_same_state(before, sampler.state_dict())
    rb.extend(_td(3, seed=1))  # once written, the same update is taken
    rb.update_priority(torch.tensor([1, 5]), torch.tensor([2.0, 9.0]))


@pytest.mark.parametrize("make", SAMPLERS)
@pytest.mark.parametrize("storage", ["lazy_tensor", "lazy_memmap", "list"])
def test_every_storage_kind_samples_with_its_info(make, storage: str, tmp_path) -> None:  # noqa: ANN001
    from torchrl.data import LazyMemmapStorage, ListStorage, ReplayBuffer

    n = 16
    if storage == "list":  # a plain ReplayBuffer over a list of tensordicts
        rb = ReplayBuffer(storage=ListStorage(n), sampler=make(n), batch_size=4)
        rb.extend(list(_td(n).unbind(0)))
        out, info = rb.sample(return_info=True)
        assert len(out) == 4
    else:
        st = LazyTensorStorage(n) if storage == "lazy_tensor" else LazyMemmapStorage(n, scratch_dir=tmp_path)
        rb = TensorDictReplayBuffer(storage=st, sampler=make(n), batch_size=4)
        rb.extend(_td(n))
        out, info = rb.sample(return_info=True)
        assert out.batch_size == torch.Size([4])
    idx = torch.as_tensor(info["index"]).reshape(-1)
    assert idx.shape == (4,) and int(idx.min()) >= 0 and int(idx.max()) < n
    w = torch.as_tensor(info["priority_weight"]).reshape(-1)
    assert w.shape == (4,) and bool(torch.isfinite(w).all()) and bool((w > 0).all())


def test_tensor_valued_alpha_and_beta_as_torchrl_schedulers_set_them() -> None:
    """TorchRL's schedulers and configs may hold one-element tensors; they are taken as numbers."""
    sampler = PERSampler(8, alpha=torch.tensor(1.0), beta=torch.tensor(0.1), seed=0)
    assert (sampler.alpha, sampler.beta) == (1.0, pytest.approx(0.1))
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), sampler=sampler, batch_size=4)
    rb.extend(_td(8))
    sched = LinearScheduler(sampler, param_name="alpha", final_value=torch.tensor(0.5), num_steps=2)
    sched.step()
    sched.step()
    assert isinstance(sampler.alpha, float) and sampler.alpha == pytest.approx(0.5)
    sampler.beta = torch.tensor(0.7)
    rb.sample()
    assert sampler.index.beta == pytest.approx(0.7)


def test_alpha_set_on_an_empty_sampler_does_not_warn() -> None:
    sampler = PERSampler(4, alpha=0.0, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sampler.alpha = 0.5
        sampler.alpha = 0.0


def test_a_loaded_state_does_not_alias_its_source() -> None:
    sampler = PERSampler(8, alpha=0.7, seed=0)
    sampler.extend(torch.arange(5))
    sampler.update_priority(torch.arange(5), torch.arange(1.0, 6.0))
    state = sampler.state_dict()
    again = PERSampler(8, alpha=0.7, seed=0)
    again.load_state_dict(state)
    before = again.index.priorities(np.arange(5)).copy()
    state["index"]["leaves"][:] += 1000.0
    np.testing.assert_array_equal(again.index.priorities(np.arange(5)), before)
