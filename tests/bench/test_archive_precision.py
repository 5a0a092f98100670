"""An archive's precision: diagnostics and timings to four significant digits, every metric exactly."""

from __future__ import annotations

import json
import math

import pytest

from perdpp.bench.archive import (
    ROUNDED_COLUMNS,
    ROUNDED_DIGITS,
    comparable,
    content,
    pack_curve,
    round_curve,
    unpack_curve,
)

EPOCHS = [
    {
        "epoch": 1,
        "success_rate": 0.123456789012,
        "mean_return": -91.23456789,
        "mean_steps": 7.3333333333,
        "episodes": 12,
        "loss": 0.0123456789,
        "td_mean_abs": 1234567.891,
        "batch_logdet": -55.291988011452524,
        "wall_s": 9.68568932999915,
        "inclusion_cv": None,
        "q_max_abs": 0.0,
        "never_drawn": float("nan"),
    },
    {
        "epoch": 2,
        "success_rate": 2 / 3,
        "mean_return": 1e-17,
        "mean_steps": 1.0,
        "episodes": 30,
        "loss": 3.0,
        "td_mean_abs": -9.99996,
        "batch_logdet": -1.0000500001e-12,
        "wall_s": 19.0000001,
        "inclusion_cv": 1.3849,
        "q_max_abs": 12,
        "never_drawn": float("inf"),
    },
]


def test_the_rounded_columns_keep_four_significant_digits_and_the_metrics_all() -> None:
    got = round_curve(EPOCHS)
    for before, after in zip(EPOCHS, got, strict=True):
        assert list(after) == list(before)
        for k, v in before.items():
            w = after[k]
            if k not in ROUNDED_COLUMNS or not isinstance(v, float) or not math.isfinite(v) or v == 0.0:
                assert w is v or (isinstance(v, float) and math.isnan(v) and math.isnan(w)), k
            else:
                assert w == float(f"{v:.{ROUNDED_DIGITS}g}") and abs(w - v) <= 5e-4 * abs(v), k
    assert got[0]["loss"] == 0.01235 and got[0]["td_mean_abs"] == 1235000.0 and got[1]["td_mean_abs"] == -10.0
    assert got[1]["q_max_abs"] == 12 and isinstance(got[1]["q_max_abs"], int)  # an int is held as it is
    assert got[0]["success_rate"] == 0.123456789012 and got[1]["mean_return"] == 1e-17


def test_rounding_is_idempotent_and_packing_rounds() -> None:
    once = round_curve(EPOCHS)
    assert content({"result": {"curve": round_curve(once)}}) == content({"result": {"curve": once}})
    packed = pack_curve(EPOCHS)
    assert set(packed) == {"epochs", "columns"} and packed["columns"]["loss"] == [0.01235, 3.0]
    assert round_curve(packed) == packed
    assert content({"result": {"curve": unpack_curve(packed)}}) == content({"result": {"curve": once}})
    # A curve whose epochs have other keys stays a list, rounded all the same.
    ragged = [EPOCHS[0], {"epoch": 2, "loss": 0.987654}]
    assert pack_curve(ragged) == [round_curve([EPOCHS[0]])[0], {"epoch": 2, "loss": 0.9877}]


@pytest.mark.parametrize("field", ["config", "run", "seed"])
def test_only_the_result_s_curve_is_compared_in_the_archive_s_precision(field: str) -> None:
    value = {"loss": 0.0123456789}
    assert comparable(field, value) is value
    result = {"final_success": 0.123456789012, "wall_s": 9.68568932999915, "curve": EPOCHS}
    got = comparable("result", result)
    assert got["final_success"] == result["final_success"] and got["wall_s"] == result["wall_s"]
    assert json.dumps(got["curve"]) == json.dumps(round_curve(EPOCHS))  # NaN spelt alike
    full = {"seed": 0, "result": result}
    archived = {"seed": 0, "result": {**result, "curve": pack_curve(EPOCHS)}}
    assert content(full) == content(archived)
    moved = {"seed": 0, "result": {**result, "curve": [{**EPOCHS[0], "loss": 0.01236}, EPOCHS[1]]}}
    assert content(moved) != content(full)  # a change the archive can hold still counts
    exact = {"seed": 0, "result": {**result, "curve": [{**EPOCHS[0], "success_rate": 0.1234567890121}, EPOCHS[1]]}}
    assert content(exact) != content(full)  # a metric counts to its last digit
