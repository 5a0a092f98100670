"""Saved Gymnasium runs: ``perdpp train --save`` and ``perdpp eval`` on CartPole-v1 and MinAtar, their checks.

A damaged or inconsistent checkpoint is refused in one line naming the file (exit 2); the
maze options of ``perdpp eval`` are refused on a Gymnasium run; the maze checkpoint keeps
its three keys.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from perdpp.bench.cli import main

TINY = [
    "--set",
    "train.epochs=2",
    "--set",
    "train.epoch_steps=200",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "agent.batch_size=16",
    "--set",
    "agent.hidden=16",
    "--set",
    "sampler.capacity=500",
]


def _train(d: Path, env: str, seeds: str, *extra: str) -> Path:
    argv = ["train", "--agent", "dqn", "--env", env, "--seeds", seeds, "--quiet", "--save", str(d), *TINY, *extra]
    assert main(argv) == 0
    return d


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _train(tmp_path_factory.mktemp("cp") / "run", "CartPole-v1", "0,1")


@pytest.fixture(scope="module")
def breakout(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("minatar")
    return _train(
        tmp_path_factory.mktemp("mb") / "run",
        "MinAtar/Breakout-v0",
        "0,1",
        "--set",
        "agent.network=minatar",
        "--set",
        "train.epoch_steps=100",
    )


def _eval_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    capsys.readouterr()
    assert main(["eval", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _blob(d: Path) -> dict:
    return torch.load(d / "networks.pt", weights_only=True)


def _fresh_greedy(env_id: str, q: Callable[[np.ndarray], np.ndarray], reset_seed: int, cap: int) -> tuple[float, int]:
    """One greedy episode written out here, apart from the suite's rollout code: (return, length)."""
    from perdpp.envs.gym_spec import load_gym_task, make_env

    env = make_env(load_gym_task(env_id))
    obs, _ = env.reset(seed=reset_seed)
    ret, n = 0.0, 0
    while True:
        a = int(np.argmax(q(np.asarray(obs, np.float32).reshape(-1))))
        obs, r, te, tr, _ = env.step(a)
        ret, n = ret + float(r), n + 1
        if te or tr or n >= cap:
            return ret, n


def _default_reset_seed() -> int:
    from perdpp.agents.seeds import STREAM_EVAL, stream_seed

    return stream_seed(0, STREAM_EVAL) % (2**31)


def _mlp_q(params: list[torch.Tensor], i: int) -> Callable[[np.ndarray], np.ndarray]:
    """Seed row i of a saved MLP as a plain numpy ReLU network."""
    layers = [p[i].numpy().astype(np.float64) for p in params]

    def q(x: np.ndarray) -> np.ndarray:
        h = x.astype(np.float64)[None]
        for j in range(0, len(layers), 2):
            h = h @ layers[j] + layers[j + 1]
            if j + 2 < len(layers):
                h = np.maximum(h, 0.0)
        return h[0]

    return q


def test_cartpole_save_writes_the_task_network(cartpole: Path) -> None:
    assert {p.name for p in cartpole.iterdir()} == {"config.json", "results.jsonl", "networks.pt"}
    b = _blob(cartpole)
    assert b["kind"] == "gym" and b["env"] == "CartPole-v1" and b["network"] == "mlp"
    assert b["obs_shape"] == [4] and b["obs_dim"] == 4 and b["n_actions"] == 2 and b["hidden"] == [16]
    assert b["seeds"] == [0, 1] and [tuple(p.shape) for p in b["params"]] == [
        (2, 4, 16),
        (2, 1, 16),
        (2, 16, 2),
        (2, 1, 2),
    ]
    from perdpp.agents.gym_result import GymRunResult
    from perdpp.agents.persist import load_run

    cfg, results, nets = load_run(cartpole)
    assert cfg.env.kind == "gym" and all(isinstance(r, GymRunResult) for r in results) and nets.seeds == [0, 1]


def test_cartpole_eval_matches_a_fresh_greedy_rollout(cartpole: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = _eval_json(capsys, str(cartpole))
    for key in ("kind", "map", "map_digest", "episodes", "seed", "max_episode_steps", "step_limit", "seeds"):
        assert key in report
    assert report["kind"] == "gym" and report["map"] == "CartPole-v1" and report["episodes"] == 1
    assert report["max_episode_steps"] == 500 == report["step_limit"]
    params = _blob(cartpole)["params"]
    assert [s["seed"] for s in report["seeds"]] == [0, 1]
    for i, s in enumerate(report["seeds"]):
        for key in ("mean_return", "std_return", "mean_length", "returns", "lengths"):
            assert key in s
        ret, n = _fresh_greedy("CartPole-v1", _mlp_q(params, i), _default_reset_seed(), 500)
        assert s["returns"] == [ret] and s["lengths"] == [n] and s["mean_return"] == ret and s["std_return"] == 0.0

    three = _eval_json(capsys, str(cartpole), "--episodes", "3")
    for one, many in zip(report["seeds"], three["seeds"]):
        assert len(many["returns"]) == 3 and many["returns"][0] == one["returns"][0]
        assert many["mean_return"] == pytest.approx(np.mean(many["returns"]))
        assert many["std_return"] == pytest.approx(np.std(many["returns"]))
        assert many["mean_length"] == pytest.approx(np.mean(many["lengths"]))
    other = _eval_json(capsys, str(cartpole), "--seed", "7")
    ret, n = _fresh_greedy("CartPole-v1", _mlp_q(params, 0), _seed_of(7), 500)
    assert other["seed"] == 7 and other["seeds"][0]["returns"] == [ret]

    assert main(["eval", str(cartpole), "--episodes", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("CartPole-v1: 2 greedy episode(s) per seed") and "time limit 500 steps" in out[0]
    assert out[1].split() == ["seed", "return", "std", "length"] and [row.split()[0] for row in out[2:]] == ["0", "1"]


def _seed_of(seed: int) -> int:
    from perdpp.agents.seeds import STREAM_EVAL, stream_seed

    return stream_seed(seed, STREAM_EVAL) % (2**31)


def test_cartpole_eval_ends_at_the_time_limit(
    cartpole: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A policy that balances the pole for ever is cut at CartPole-v1's registered 500 steps."""
    d = tmp_path / "run"
    shutil.copytree(cartpole, d)
    b = _blob(d)
    w = torch.tensor([0.1, 0.5, 10.0, 2.0])
    w1, b1, w2, b2 = (torch.zeros_like(p) for p in b["params"])
    w1[:, :, 0], w1[:, :, 1] = w, -w  # h0 = relu(w.x), h1 = relu(-w.x)
    w2[:, 0, 1], w2[:, 1, 0] = 1.0, 1.0  # Q(right) = h0, Q(left) = h1: push right when w.x > 0
    b["params"] = [w1, b1, w2, b2]
    torch.save(b, d / "networks.pt")
    report = _eval_json(capsys, str(d), "--episodes", "3")
    for s in report["seeds"]:
        assert s["lengths"] == [500, 500, 500] and s["returns"] == [500.0, 500.0, 500.0]


def test_breakout_save_and_eval(breakout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from perdpp.agents import convnet

    b = _blob(breakout)
    assert b["network"] == "minatar" and b["obs_shape"] == [10, 10, 4] and b["n_actions"] == 6
    assert b["conv_channels"] == 16 and b["hidden"] == [16]
    shapes = convnet.param_shapes((10, 10, 4), 6, 16, 16)
    assert [tuple(p.shape) for p in b["params"]] == [(2, *s) for s in shapes]
    report = _eval_json(capsys, str(breakout))
    assert report["map"] == "MinAtar/Breakout-v0" and report["max_episode_steps"] is None
    from perdpp.envs.gym_spec import UNLIMITED_EVAL_STEPS

    assert report["step_limit"] == UNLIMITED_EVAL_STEPS
    net = convnet.ConvNet((10, 10, 4), 6, hidden=16)
    flat = torch.cat([p.reshape(2, -1) for p in b["params"]], dim=1).numpy()
    for i, s in enumerate(report["seeds"]):

        def q(x: np.ndarray, i: int = i) -> np.ndarray:
            return net.forward(np.ascontiguousarray(flat[i : i + 1]), x[None, None])[0][0, 0]

        ret, n = _fresh_greedy("MinAtar/Breakout-v0", q, _default_reset_seed(), UNLIMITED_EVAL_STEPS)
        assert s["returns"] == [ret] and s["lengths"] == [n]
    assert main(["eval", str(breakout)]) == 0
    assert "no time limit, cut at" in capsys.readouterr().out


def test_breakout_eval_is_cut_at_the_step_cap(breakout: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An id without a time limit is cut where training's evaluation cuts it (envs.gym_spec.UNLIMITED_EVAL_STEPS)."""
    from perdpp.agents.persist import evaluate

    full = evaluate(breakout, episodes=2)
    monkeypatch.setattr("perdpp.envs.gym_spec.UNLIMITED_EVAL_STEPS", 3)
    cut = evaluate(breakout, episodes=2)
    assert cut["step_limit"] == 3
    for f, c in zip(full["seeds"], cut["seeds"]):
        assert c["lengths"] == [min(n, 3) for n in f["lengths"]]


def _missing_key(b: dict) -> None:
    del b["n_actions"]


def _wrong_shape(b: dict) -> None:
    b["params"][0] = b["params"][0][:, :3]


def _nan_weight(b: dict) -> None:
    b["params"][2][1, 0, 0] = float("nan")


def _wrong_dtype(b: dict) -> None:
    b["params"][3] = b["params"][3].double()


def _wrong_actions(b: dict) -> None:
    b["n_actions"] = 3


def _wrong_env(b: dict) -> None:
    b["env"] = "Acrobot-v1"


def _wrong_network(b: dict) -> None:
    b["network"] = "minatar"


def _maze_checkpoint(b: dict) -> None:
    for key in ("kind", "env", "network", "obs_shape", "obs_dim", "n_actions"):
        del b[key]


def _seed_mismatch(b: dict) -> None:
    b["seeds"] = [0, 5]


def _too_few_tensors(b: dict) -> None:
    b["params"] = b["params"][:3]


DAMAGE: dict[str, tuple[Callable[[dict], None], str]] = {
    "missing key": (_missing_key, "networks.pt: missing 'n_actions'"),
    "wrong shape": (_wrong_shape, "networks.pt: params[0] has shape (2, 3, 16), expected (2, 4, 16)"),
    "nan weight": (_nan_weight, "networks.pt: params[2] holds NaN or infinite weights"),
    "wrong dtype": (_wrong_dtype, "networks.pt: params[3] is torch.float64"),
    "wrong actions": (_wrong_actions, "networks.pt: n_actions 3 but CartPole-v1's mlp network"),
    "wrong env": (_wrong_env, "networks.pt: env 'Acrobot-v1' but config.json says env.map 'CartPole-v1'"),
    "wrong network": (_wrong_network, "networks.pt: network 'minatar' but config.json says agent.network 'mlp'"),
    "maze checkpoint": (_maze_checkpoint, "networks.pt: missing 'kind'"),
    "seed mismatch": (_seed_mismatch, "networks.pt holds seeds [0, 5] but results.jsonl seeds [0, 1]"),
    "too few tensors": (_too_few_tensors, "networks.pt: params must be 4 tensors for the mlp network of CartPole-v1"),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_gym_checkpoint_is_one_line_exit_2(
    case: str, cartpole: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "copy"
    shutil.copytree(cartpole, d)
    damage, message = DAMAGE[case]
    b = _blob(d)
    damage(b)
    torch.save(b, d / "networks.pt")
    code = main(["eval", str(d), "--json"])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == "", captured.out
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert message in lines[0] and str(d) in lines[0], lines[0]


def test_config_of_an_unknown_id_is_one_line(
    cartpole: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "copy"
    shutil.copytree(cartpole, d)
    meta = json.loads((d / "config.json").read_text())
    meta["config"]["env.map"] = "NoSuchTask-v0"
    (d / "config.json").write_text(json.dumps(meta))
    assert main(["eval", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{d}/config.json" in err[0] and "NoSuchTask-v0" in err[0], err


@pytest.mark.parametrize(
    "option", [["--map", "map1"], ["--random-starts"], ["--png", "paths.png"], ["--map", "map2", "--png", "p.png"]]
)
def test_maze_options_are_refused_on_a_gym_run(
    option: list[str],
    cartpole: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["eval", str(cartpole), *option]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err and captured.out == "", captured.err
    flags = [o for o in option if o.startswith("--")]
    assert lines[0].startswith(f"perdpp: {', '.join(flags)}: ") and "maze option" in lines[0], lines[0]
    assert "valid for it: --episodes, --seed, --json" in lines[0] and str(cartpole) in lines[0]
    assert not list(tmp_path.iterdir())  # no picture drawn


def test_evaluate_refuses_maze_options_on_a_gym_run(cartpole: Path) -> None:
    from perdpp.agents.persist import evaluate

    with pytest.raises(ValueError, match="random_starts: maze option, not for a Gymnasium task"):
        evaluate(cartpole, random_starts=True)
    with pytest.raises(ValueError, match="map: maze option"):
        evaluate(cartpole, map="map1")


def test_acrobot_save_and_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = _train(tmp_path / "run", "Acrobot-v1", "3", "--set", "train.epochs=1")
    report = _eval_json(capsys, str(d))
    assert report["max_episode_steps"] == 500 and [s["seed"] for s in report["seeds"]] == [3]
    ret, n = _fresh_greedy("Acrobot-v1", _mlp_q(_blob(d)["params"], 0), _default_reset_seed(), 500)
    assert report["seeds"][0]["returns"] == [ret] and report["seeds"][0]["lengths"] == [n]


def test_maze_checkpoint_keeps_its_three_keys(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "maze"
    fast = ["--set", "env.max_episode_steps=20", "--set", "train.epoch_steps=40", "--set", "agent.learning_starts=40"]
    assert main(["train", "--agent", "dqn", "--seeds", "0", "--epochs", "1", "--quiet", "--save", str(d), *fast]) == 0
    assert set(_blob(d)) == {"seeds", "hidden", "params"}
    report = _eval_json(capsys, str(d))
    assert "kind" not in report and report["map"] == "map1" and [s["seed"] for s in report["seeds"]] == [0]


def test_multi_agent_runs_are_still_not_saved(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--agent", "dqn", "--env", "multi", "--save", str(tmp_path / "m"), "--quiet"]) == 2
    assert "--save is not available with --env multi" in capsys.readouterr().err
