"""``perdpp.integrations.torchrl`` against the real TorchRL: buffer paths, state, errors, a DQNLoss loop."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from scipy.stats import chisquare  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer  # noqa: E402
from torchrl.data.replay_buffers.samplers import PrioritizedSampler  # noqa: E402
from torchrl.modules import MLP, QValueActor  # noqa: E402
from torchrl.objectives import DQNLoss, HardUpdate  # noqa: E402

from perdpp.integrations.torchrl import DPPSampler, PERDPPSampler, PERSampler  # noqa: E402

from maze_helpers import greedy_reaches_goal, small_maze_env  # noqa: E402


def _transitions(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=g)
    action = torch.nn.functional.one_hot(torch.randint(0, 3, (n,), generator=g), 3)
    return TensorDict(
        {
            "observation": obs,
            "action": action,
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


def _buffer(sampler, capacity: int = 64, batch_size: int = 8) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), sampler=sampler, batch_size=batch_size)


def test_priorities_change_through_the_buffers_own_update_path() -> None:
    sampler = PERDPPSampler(64, refresh="chosen", seed=0)
    assert isinstance(sampler, PrioritizedSampler)
    rb = _buffer(sampler)
    rb.extend(_transitions(40))
    batch = rb.sample()
    idx = batch["index"].numpy()
    assert len(set(idx.tolist())) == 8 and idx.max() < 40
    np.testing.assert_array_equal(batch["id"].numpy(), idx)  # the rows are the sampled slots
    assert np.all(sampler.index.priorities(np.arange(40)) == 1.0)  # new data: the initial max
    td = torch.linspace(0.5, 4.0, 8)
    batch.set("td_error", td)
    rb.update_tensordict_priority(batch)
    eps, alpha = sampler.params.eps, sampler.params.alpha
    np.testing.assert_allclose(sampler.index.priorities(idx), (td.numpy() + eps) ** alpha, rtol=1e-6)
    rb.update_priority(torch.tensor([0, 1]), torch.tensor([9.0, 0.0]))  # the buffer's other path
    np.testing.assert_allclose(sampler.index.priorities([0, 1]), [(9 + eps) ** alpha, eps**alpha])
    # new data arrives at the running maximum
    rb.extend(_transitions(5, seed=1))
    np.testing.assert_allclose(sampler.index.priorities(np.arange(40, 45)), (9 + eps) ** alpha)


def test_paper_weights_are_the_per_weights_of_the_draw() -> None:
    sampler = PERDPPSampler(64, refresh="chosen", seed=3, beta0=0.5, beta_steps=10, weights="paper")
    rb = _buffer(sampler)
    rb.extend(_transitions(50))
    rb.update_priority(torch.arange(50), torch.linspace(0.1, 5.0, 50))
    batch = rb.sample()
    prio = sampler.index.priorities(batch["index"].numpy())
    p_min = sampler.index.priorities(np.arange(50)).min()
    np.testing.assert_allclose(batch["priority_weight"].numpy(), (prio / p_min) ** -0.5, rtol=1e-6)
    assert sampler.beta == 0.5
    rb.sample()
    assert sampler.beta == pytest.approx(0.55)


def test_candidate_refresh_calls_td_fn_on_the_stored_candidates() -> None:
    seen = []

    def td_fn(cand: TensorDict) -> torch.Tensor:
        seen.append(cand["id"].clone())
        return cand["id"].double() / 10  # |TD| = slot / 10

    sampler = PERDPPSampler(64, td_fn=td_fn, candidate_multiple=3, seed=1)
    rb = _buffer(sampler)
    rb.extend(_transitions(30))
    rb.sample()
    assert seen[0].shape == (24,)  # K = 3 x 8 candidates, duplicates included
    cand = seen[0].numpy()
    eps, alpha = sampler.params.eps, sampler.params.alpha
    np.testing.assert_allclose(sampler.index.priorities(cand), (cand / 10 + eps) ** alpha)


def test_state_dict_round_trip_continues_identically(tmp_path) -> None:
    def make() -> TensorDictReplayBuffer:
        return _buffer(PERDPPSampler(64, refresh="chosen", seed=0))

    a = make()
    a.extend(_transitions(40))
    a.update_priority(torch.arange(40), torch.rand(40, generator=torch.Generator().manual_seed(2)))
    a.sample()
    b = make()
    b.load_state_dict(a.state_dict())
    a.dumps(tmp_path / "rb")
    c = make()
    c.loads(tmp_path / "rb")
    for _ in range(3):
        ia = a.sample()["index"]
        torch.testing.assert_close(b.sample()["index"], ia)
        torch.testing.assert_close(c.sample()["index"], ia)


def test_alpha_zero_per_is_uniform() -> None:
    sampler = PERSampler(100, alpha=0.0, seed=0)
    rb = _buffer(sampler, capacity=100, batch_size=32)
    rb.extend(_transitions(100))
    rb.update_priority(torch.arange(100), torch.rand(100) * 10)
    counts = np.zeros(100)
    for _ in range(200):
        np.add.at(counts, rb.sample()["index"].numpy(), 1)
    assert chisquare(counts).pvalue > 1e-3


def test_dpp_sampler_draws_distinct_slots() -> None:
    rb = _buffer(DPPSampler(candidate_multiple=2, seed=0))
    rb.extend(_transitions(30))
    batch = rb.sample()
    assert len(set(batch["index"].tolist())) == 8
    assert torch.all(batch["priority_weight"] == 1)


def test_bad_use_is_a_clear_error() -> None:
    rb = _buffer(PERDPPSampler(64, seed=0))
    rb.extend(_transitions(20))
    with pytest.raises(ValueError, match="needs td_fn.*set_td_fn.*refresh='chosen'"):
        rb.sample()
    rb = _buffer(PERDPPSampler(64, refresh="chosen", feature_keys=("observation", "speed")))
    rb.extend(_transitions(20))
    with pytest.raises(ValueError, match="feature key 'speed' is not in the stored tensordict"):
        rb.sample()
    with pytest.raises(ValueError, match="finite and >= 0"):
        rb.update_priority(torch.tensor([1]), torch.tensor([-1.0]))
    with pytest.raises(ValueError, match="unknown parameter.*'gamma'"):
        PERSampler(10, gamma=0.4)
    with pytest.raises(ValueError, match="give beta .* or beta0/beta_steps"):
        PERSampler(10, beta=0.4, beta0=0.5)
    with pytest.raises(ValueError, match="reduction 'last' is not one of max, min, mean, median, sum"):
        PERSampler(10, reduction="last")
    with pytest.raises(ValueError, match="CPU only"):
        PERSampler(10, device="meta")
    rb2 = TensorDictReplayBuffer(storage=LazyTensorStorage(8, ndim=2), sampler=PERSampler(8), batch_size=2)
    with pytest.raises(ValueError, match=r"1-D storages only .*multi-dimensional index \(shape \(8, 2\)\)"):
        rb2.extend(TensorDict({"observation": torch.zeros(2, 4, 3)}, batch_size=[2, 4]))
    with pytest.raises(ValueError, match="1-D storages only"):
        rb2.sample()
    with pytest.raises(ValueError, match="1-D storages only"):
        PERSampler(8).update_priority((torch.tensor([0]), torch.tensor([1])), torch.tensor([1.0]))


def _dqn_on_maze(steps: int, seed: int = 0) -> tuple[QValueActor, PERDPPSampler, int]:
    """DQN written with TorchRL's DQNLoss + HardUpdate, PER-DPP replay, on the small maze.

    Returns the actor, the sampler and the number of gradient steps whose
    batch priorities equal ``(|TD| + eps) ** alpha`` of that step's TD errors
    after ``update_tensordict_priority``.
    """
    torch.manual_seed(seed)
    env = small_maze_env()
    net = MLP(in_features=10, out_features=8, num_cells=[64, 64], activation_class=torch.nn.ReLU)
    actor = QValueActor(net, in_keys=["observation"], spec=OneHot(8))
    loss_fn = DQNLoss(actor, action_space="one-hot", delay_value=True, loss_function="smooth_l1")
    loss_fn.make_value_estimator(gamma=0.9)
    target = HardUpdate(loss_fn, value_network_update_interval=200)
    opt = torch.optim.Adam(loss_fn.parameters(), lr=1e-3)

    def candidate_td(cand: TensorDict) -> torch.Tensor:
        with torch.no_grad():
            loss_fn(cand)
        return cand["td_error"].sqrt().reshape(-1)  # DQNLoss writes the squared TD error

    sampler = PERDPPSampler(10_000, td_fn=candidate_td, seed=seed)
    rb = _buffer(sampler, capacity=10_000, batch_size=32)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    updates = 0
    for step in range(steps):
        if rng.random() < max(0.05, 1 - step / (0.5 * steps)):
            a = int(rng.integers(8))
        else:
            with torch.no_grad():
                a = int(net(torch.as_tensor(obs)).argmax())
        nobs, r, term, trunc, _ = env.step(a)
        rb.add(
            TensorDict(
                {
                    "observation": torch.as_tensor(obs),
                    "action": torch.nn.functional.one_hot(torch.tensor(a), 8),
                    "next": {
                        "observation": torch.as_tensor(nobs),
                        "reward": torch.tensor([r], dtype=torch.float32),
                        "done": torch.tensor([term or trunc]),
                        "terminated": torch.tensor([term]),
                    },
                },
                batch_size=[],
            )
        )
        obs = env.reset()[0] if term or trunc else nobs
        if step >= 200:
            batch = rb.sample()
            out = loss_fn(batch)
            opt.zero_grad()
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_(loss_fn.parameters(), 10.0)
            opt.step()
            target.step()
            batch.set("td_error", batch["td_error"].sqrt())
            rb.update_tensordict_priority(batch)
            stored = sampler.index.priorities(batch["index"].numpy())
            expect = (batch["td_error"].reshape(-1).double().numpy() + sampler.params.eps) ** sampler.params.alpha
            updates += int(np.allclose(stored, expect))
    return actor, sampler, updates


def test_dqn_loss_loop_fast_path() -> None:
    torch.set_num_threads(1)
    _, sampler, updates = _dqn_on_maze(300)
    assert updates == 100  # every gradient step wrote its |TD| back through the buffer
    assert sampler.index.refreshed == 100 * 4 * 32
    assert sampler.index.samples == 100


@pytest.mark.slow
def test_dqn_loss_loop_reaches_the_goal() -> None:
    torch.set_num_threads(1)
    actor, _, _ = _dqn_on_maze(6000)

    def act(obs: np.ndarray) -> int:
        with torch.no_grad():
            td = actor(TensorDict({"observation": torch.as_tensor(obs)}, batch_size=[]))
        return int(td["action"].argmax())

    assert greedy_reaches_goal(act, small_maze_env())


def test_torchrl_constructor_keywords_behave_as_torchrl() -> None:
    """beta= is one fixed IS exponent and reduction= is what TorchRL's buffers read, as in PrioritizedSampler."""
    s = PERSampler(16, alpha=0.7, beta=0.9, reduction="mean", seed=0)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16), sampler=s, batch_size=4, priority_key="td_error")
    rb.extend(TensorDict({"observation": torch.randn(8, 4, 3)}, batch_size=[8]))
    for _ in range(3):
        rb.sample()
        assert s.beta == 0.9
    assert s.reduction == "mean"
    # A priority per step of each stored trajectory is reduced by the sampler's reduction.
    batch = rb.sample()
    batch["td_error"] = torch.full((4, 4), 2.0)
    batch["td_error"][:, 0] = 10.0
    rb.update_tensordict_priority(batch)
    slot = int(batch["index"][0])
    assert s.index.priorities(np.array([slot]))[0] == pytest.approx((4.0 + 1e-6) ** 0.7)


def test_storage_larger_than_the_sampler_is_one_line() -> None:
    """TorchRL's own trees are rounded up to a power of two and may take such a slot; ours refuse it clearly."""
    rb = TensorDictReplayBuffer(sampler=PERSampler(5), batch_size=2)  # ListStorage(1000)
    rb.extend(TensorDict({"a": torch.zeros(3, 1)}, batch_size=[3]))
    with pytest.raises(ValueError, match=r"PERSampler\(max_capacity=5\) was given slot 7: the storage holds more"):
        rb.extend(TensorDict({"a": torch.zeros(5, 1)}, batch_size=[5]))


def test_new_data_keeps_the_running_maximum_through_alpha_zero() -> None:
    """Annealing alpha to 0 and back: new data still gets the raw running maximum raised to the new alpha."""
    s = PERSampler(10, alpha=1.0, eps=1e-6)
    s.extend(torch.arange(6))
    s.update_priority(torch.arange(6), torch.arange(1.0, 7.0))
    s.alpha = 0.0
    assert s.default_priority == pytest.approx(6.0)
    s.update_priority(torch.tensor([0]), torch.tensor([9.0]))  # tracked at alpha 0 too
    assert s.default_priority == pytest.approx(9.0)
    with pytest.warns(UserWarning, match="away from 0"):
        s.alpha = 0.5
    s.extend(torch.tensor([6]))
    assert s.index.priorities(np.array([6]))[0] == pytest.approx((9.0 + 1e-6) ** 0.5)
    restored = PERSampler(10, alpha=1.0, eps=1e-6)
    s.alpha = 0.0
    restored.load_state_dict(s.state_dict())
    assert restored.default_priority == pytest.approx(9.0)


def test_dpp_features_from_a_storage_of_plain_items_is_one_line() -> None:
    """A ListStorage of plain Python items has no named keys for the DPP's features."""
    from torchrl.data import ListStorage, ReplayBuffer

    rb = ReplayBuffer(storage=ListStorage(16), sampler=PERDPPSampler(16, refresh="chosen"), batch_size=2)
    rb.extend([[1.0, 2.0]] * 8)
    with pytest.raises(ValueError, match=r"DPP features are named keys .* but this storage holds list items"):
        rb.sample()


def test_dpp_features_of_a_plain_tensor_storage_are_its_items() -> None:
    from torchrl.data import ListStorage, ReplayBuffer

    from perdpp.integrations.torchrl import storage_features

    storage = LazyTensorStorage(8)
    storage.set(torch.arange(4), torch.tensor([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0], [6.0, 1.0]]))
    x = storage_features(storage, np.arange(4), ())
    np.testing.assert_allclose(x[:, 0], (np.array([0, 2, 4, 6]) - 3) / np.std([0, 2, 4, 6]))
    np.testing.assert_array_equal(x[:, 1], 0.0)  # a constant column
    sampler = PERDPPSampler(16, refresh="chosen")
    rb = ReplayBuffer(storage=LazyTensorStorage(16), sampler=sampler)
    rb.extend(torch.randn(8, 3))
    _, info = rb.sample(4, return_info=True)
    assert len(set(info["index"].tolist())) == 4  # PER-DPP's batch: distinct slots
    listed = ListStorage(8)
    listed.set(list(range(4)), [torch.tensor([0.0, 1.0]), torch.tensor([2.0, 1.0]), torch.tensor([4.0, 1.0]), x[:1, 0]])
    with pytest.raises(ValueError, match="this storage holds list items"):  # tensors of two sizes
        storage_features(listed, np.arange(4), ())
    listed.set([3], [torch.tensor([6.0, 1.0])])
    np.testing.assert_allclose(storage_features(listed, np.arange(4), ()), x)
