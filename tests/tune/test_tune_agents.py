"""One small study on the real agents package (PDED), end to end through the CLI."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from perdpp.bench.tune.storage import open_storage

from tune_helpers import run_cli, summary

TINY = [
    "--set",
    "train.epoch_steps=100",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "train.final_window=2",
    "--set",
    "sampler.capacity=2000",
]


def test_pded_study_end_to_end(storage: Path) -> None:
    proc = run_cli(
        [
            "tune",
            "--agent",
            "pded",
            "--maps",
            "map1,map3",
            "--seeds",
            "0-1",
            "--trials",
            "2",
            "--epochs",
            "2",
            "--storage",
            str(storage),
            "--study",
            "real",
            "--quiet",
            "--json",
            *TINY,
        ]
    )
    assert proc.returncode == 0, proc.stderr
    assert summary(proc)["finished"] == 2
    trials = optuna.load_study(study_name="real", storage=open_storage(str(storage))).get_trials()
    for t in trials:
        assert t.state == TrialState.COMPLETE
        assert 0.0 <= t.value <= 1.0
        assert set(t.user_attrs["auc_by_map"]) == {"map1", "map3"}
        assert 0.0 <= t.user_attrs["final_success"] <= 1.0
        assert sorted(t.intermediate_values) == [0, 1, 2, 3]  # 2 maps x 2 epochs
        assert 1 <= t.params["sampler.candidate_multiple"] <= 16


@pytest.mark.parametrize(
    "text, key",
    [
        ("[sampler.alpha]\nlow = -1.0\nhigh = -0.5\n", "sampler.alpha"),  # agents rejects alpha < 0
        ("[sampler.beta0]\nlow = 0.5\nhigh = 1.5\n", "sampler.beta0"),  # valid middle, invalid upper end
    ],
)
def test_space_values_reach_the_agents_config(text: str, key: str, storage: Path, tmp_path: Path) -> None:
    # The searched keys are checked by the real config before any trial runs.
    space = tmp_path / "bad.toml"
    space.write_text(text)
    proc = run_cli(
        [
            "tune",
            "--agent",
            "pded",
            "--maps",
            "map1",
            "--seeds",
            "0",
            "--trials",
            "1",
            "--epochs",
            "2",
            "--storage",
            str(storage),
            "--space",
            str(space),
            *TINY,
        ]
    )
    assert proc.returncode == 2
    assert key in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


class _Result:
    def __init__(self, curve: list[float]) -> None:
        self.curve = curve

    def to_dict(self) -> dict:
        return {
            "final_success": self.curve[-1],
            "curve": [{"epoch": i + 1, "success_rate": r} for i, r in enumerate(self.curve)],
        }


def test_agents_trainer_reports_every_epoch_through_the_hook(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    import numpy as np

    from perdpp import agents  # noqa: F401 - loads the module agents.train (the package attribute is the function)
    from perdpp.bench.tune.trainer import AgentsTrainer

    agents_train = sys.modules["perdpp.agents.loop"]

    seen: list[tuple[int, list[float]]] = []

    def fake_train_group(cfg, seeds, progress=None, *, threads=1, on_epoch=None):  # noqa: ANN001, ANN202
        curves = [[0.1, 0.2], [0.3, 0.4]]
        for e in range(2):
            on_epoch(e, np.array([c[e] for c in curves]))
        return agents_train.TrainedGroup([_Result(c) for c in curves], None)

    trainer = AgentsTrainer()
    monkeypatch.setattr(agents_train, "train_group", fake_train_group)
    out = trainer.train(
        "pded",
        {"env.map": "map1", "train.epochs": 2, "train.final_window": 1},
        [0, 1],
        lambda e, r: seen.append((e, r.tolist())),
    )
    assert seen == [(0, [0.1, 0.3]), (1, [0.2, 0.4])]
    assert out.success.tolist() == [[0.1, 0.2], [0.3, 0.4]]
    assert out.final_success.tolist() == [0.2, 0.4]
