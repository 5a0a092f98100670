"""Search space: defaults, extras, TOML overrides, and every bad input exiting 2 with one line."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest

from perdpp.bench.cli import main
from perdpp.bench.tune.space import DEFAULT, EXTRAS, build_space, parse_extras, read_space_file

from tune_helpers import SYNTH
from tune_synthetic import KEYS


def test_default_space_is_the_three_replay_keys() -> None:
    space = build_space(KEYS)
    assert space.keys == ("sampler.candidate_multiple", "sampler.alpha", "sampler.beta0")
    cm = space.params[0]
    assert (cm.kind, cm.low, cm.high) == ("int", 1, 16)
    assert all(p.doc for p in DEFAULT)


def test_extras_by_name_or_key_each_with_a_range() -> None:
    assert parse_extras("lr,agent.target_period") == ["lr", "target_period"]
    space = build_space(KEYS, ["eps_schedule", "bandwidth_scale"])
    assert {"agent.eps_decay_steps", "agent.eps_end", "sampler.bandwidth"} <= set(space.keys)
    for specs in EXTRAS.values():
        for p in specs:
            p.check()  # documented ranges are valid
            assert p.doc


def test_space_file_overrides_adds_and_disables(tmp_path: Path) -> None:
    f = tmp_path / "space.toml"
    f.write_text(
        '[sampler.candidate_multiple]\nlow = 2\nhigh = 8\n\n["agent.lr"]\nlow = 1e-4\nhigh = 1e-3\n'
        "log = true\n\n[sampler.beta0]\nenabled = false\n\n[agent.gamma]\nlow = 0.9\nhigh = 0.99\n\n"
        '[elastic.rule]\nchoices = ["table", "section"]\n'
    )
    space = build_space(KEYS, [], read_space_file(f))
    by_key = {p.key: p for p in space.params}
    assert (by_key["sampler.candidate_multiple"].low, by_key["sampler.candidate_multiple"].high) == (2, 8)
    assert by_key["agent.lr"].log and by_key["agent.lr"].kind == "float"
    assert "sampler.beta0" not in by_key
    assert by_key["agent.gamma"].kind == "float"
    assert by_key["elastic.rule"].choices == ("table", "section")
    # The ranges really reach Optuna: every suggested value lies inside them.
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(20):
        params = space.suggest(study.ask())
        assert 2 <= params["sampler.candidate_multiple"] <= 8
        assert 1e-4 <= params["agent.lr"] <= 1e-3
        assert params["elastic.rule"] in ("table", "section")


BAD_FILES = {
    "inverted": ("[sampler.alpha]\nlow = 0.9\nhigh = 0.1\n", "inverted range"),
    "empty": ("[sampler.alpha]\nlow = 0.5\nhigh = 0.5\n", "empty range"),
    "unknown_key": ("[sampler.alhpa]\nlow = 0.1\nhigh = 0.5\n", "unknown parameter 'sampler.alhpa'"),
    "unknown_field": ("[sampler.alpha]\nlow = 0.1\nhi = 0.5\n", "unknown field 'hi'"),
    "log_zero": ("[agent.lr]\nlow = 0.0\nhigh = 0.1\nlog = true\n", "log range needs low > 0"),
    "int_bounds": ("[sampler.candidate_multiple]\nlow = 1.5\nhigh = 4\n", "low must be an integer"),
    "empty_choices": ("[elastic.rule]\nchoices = []\n", "empty choices"),
    "not_a_table": ('"sampler.alpha" = 0.3\n', "must be a table"),
    "bad_toml": ("[sampler.alpha\nlow = 1\n", "invalid TOML"),
    "str_range": ("[elastic.rule]\nlow = 1\nhigh = 2\n", "needs choices"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_space_file_exits_2_with_one_line(case: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    text, message = BAD_FILES[case]
    f = tmp_path / "space.toml"
    f.write_text(text)
    storage = tmp_path / "t.log"
    rc = main(["tune", "--trainer", SYNTH, "--storage", str(storage), "--space", str(f), "--trials", "2"])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not storage.exists()  # rejected before any study was created


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--extra", "lr,momentum"], "unknown parameter 'momentum'"),
        (["--extra", "lr,"], "empty name"),
        (["--set", "agent.lrr=1"], "unknown config key 'agent.lrr'"),
        (["--set", "sampler.alpha=0.5"], "also searched"),
        (["--set", "env.map=map2"], "use --maps"),
        (["--space", "/nonexistent/space.toml"], "cannot read"),
        (["--seeds", "3-1"], "range end is below its start"),
        (["--maps", "map1,,map2"], "empty item"),
        (["--agent", "nope"], "unknown agent 'nope'"),
        (["--trials", "0"], "--trials: must be at least 1"),
        (["--workers", "0"], "--workers: must be at least 1"),
        (["--pruner", "bogus"], "invalid choice"),
        (["--pruner", "none", "--pruner-warmup", "3"], "--pruner-warmup: there is no pruner"),
        (["--epochs", "4", "--maps", "map1,map2", "--pruner-warmup", "8"], "--pruner-warmup: must be in [0, 7]"),
        (["--pruner", "hyperband", "--pruner-warmup", "0"], "--pruner-warmup: must be in [1,"),
        (["--pruner", "hyperband", "--pruner-startup", "2"], "only the median pruner has startup trials"),
        (["--pruner-startup", "-1"], "--pruner-startup: must be at least 0"),
        (["--trainer", "no_such_module:X"], "cannot import"),
    ],
)
def test_bad_options_exit_2(argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["tune", "--trainer", SYNTH, "--storage", str(tmp_path / "t.log"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def _spec_of(argv: list[str]):  # noqa: ANN202 - a TuneSpec
    from perdpp.bench.cli import build_parser
    from perdpp.bench.commands.tune import build_spec
    from perdpp.bench.tune.trainer import AgentsTrainer

    args = build_parser("tune").parse_args(["tune", *argv])
    return build_spec(args, AgentsTrainer())


@pytest.mark.parametrize(
    "argv, keys",
    [
        (["--agent", "pded"], ("sampler.candidate_multiple", "sampler.alpha", "sampler.beta0")),
        (["--agent", "dqn", "--set", "sampler.name=per"], ("sampler.alpha", "sampler.beta0")),
        (["--agent", "dqn", "--extra", "lr"], ("agent.lr",)),
        (
            ["--agent", "dqn", "--set", "sampler.name=dpp", "--extra", "bandwidth_scale"],
            ("sampler.candidate_multiple", "sampler.bandwidth"),
        ),
    ],
)
def test_space_follows_the_sampler(argv: list[str], keys: tuple[str, ...]) -> None:
    assert _spec_of(["--maps", "map1", *argv]).space.keys == keys


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--agent", "dqn"], "the uniform sampler uses none of"),
        (["--agent", "dqn", "--extra", "lr,bandwidth_scale"], "sampler.bandwidth: the uniform sampler does not use it"),
    ],
)
def test_space_of_keys_the_sampler_ignores_exits_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    rc = main(["tune", "--maps", "map1", "--storage", str(tmp_path / "t.log"), *argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "t.log").exists()


def test_trainer_import_touches_no_search_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A module beside the user's folder is not picked up behind their back: only
    # what the import system already reaches (PYTHONPATH, installed packages) counts.
    from perdpp.bench.tune.trainer import load_trainer

    (tmp_path / "beside_trainer.py").write_text("from tune_synthetic import Trainer\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.path", [p for p in __import__("sys").path if p not in ("", str(tmp_path))])
    before = list(__import__("sys").path)
    with pytest.raises(ValueError, match=r"--trainer: cannot import 'beside_trainer'.*PYTHONPATH"):
        load_trainer("beside_trainer:Trainer")
    assert __import__("sys").path == before
    monkeypatch.syspath_prepend(str(tmp_path))
    assert load_trainer("beside_trainer:Trainer").key_types()
