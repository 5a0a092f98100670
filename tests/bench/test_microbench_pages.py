"""The training-throughput pages from given measurements: ratios to the peer, per-repeat ranges, targets."""

from __future__ import annotations

from perdpp.bench.microbench import _page, minatar, train


def _m(steps_per_s: float) -> dict:
    timing = {"env_s": 1.0, "learner_s": 1.0, "sampler_s": 0.5, "clustering_s": 0.0, "other_s": 0.1}
    return {"steps_per_s": steps_per_s, "wall_s": 2.6, "timing": timing}


def test_ratio_rows_take_medians_and_the_range_within_each_repeat() -> None:
    data = {"peer": [_m(100), _m(200), _m(50)], "fast": [_m(1000), _m(1200), _m(800)], "warm-up": [{"wall_s": 3.0}]}
    assert _page.medians(data) == {"peer": 100, "fast": 1000}
    rows = _page.ratio_rows(data, ["peer", "fast", "absent"], "peer", {"fast": 12.0}, "steps/s")
    assert rows[0] == "| row | steps/s (aggregate) | x peer | per repeat | target | met |"
    assert rows[2] == "| peer | 100 | 1.00 |  |  |  |"
    assert rows[3] == "| fast | 1,000 | 10.00 | 6.00-16.00 | >= 12x | no |"  # 1000/100, 1200/200, 800/50
    assert len(rows) == 4


def test_a_page_without_the_peer_says_so_and_shows_no_ratio() -> None:
    rows = _page.ratio_rows({"fast": [_m(10)]}, ["fast"], "peer", {"fast": 2.0}, "frames/s")
    assert rows[2] == "| fast | 10 |  |  | >= 2x |  |"


def test_both_throughput_pages_render_from_measurements() -> None:
    data = {"sb3 dqn": [_m(600)], "dqn S=10": [_m(9000)], "warm-up": [{"wall_s": 4.0, "again_s": 1.0}]}
    text = train.page(data, quick=True)
    assert "| dqn S=10 | 9,000 | 15.00 |" in text and "- date: " in text and "load average" in text
    text = minatar.page({"sb3 dqn": [_m(300)], "dqn S=10": [_m(1500)], "warm-up": [{"wall_s": 2.0}]}, quick=True)
    assert "| dqn S=10 | 1,500 | 5.00 |" in text and "frames/s (aggregate)" in text


def _fake_dqn_py(root, body: str):  # noqa: ANN001, ANN202
    (root / "cleanrl").mkdir()
    (root / "cleanrl_utils").mkdir()
    (root / "cleanrl" / "dqn.py").write_text(body)
    return root


def test_cleanrl_row_reads_the_last_sps_dqn_py_prints(tmp_path, monkeypatch) -> None:  # noqa: ANN001
    import sys

    from perdpp.bench.microbench import cleanrl

    root = _fake_dqn_py(tmp_path, "import sys\nprint('SPS: 900')\nprint('global_step=5')\nprint('SPS: 1234')\n")
    monkeypatch.setenv("PERDPP_CLEANRL", str(root))
    monkeypatch.setenv("PERDPP_CLEANRL_PYTHON", sys.executable)
    peer = cleanrl.checkout()
    assert peer == (root, sys.executable)
    assert cleanrl._theirs(peer, 5000)["steps_per_s"] == 1234.0


def test_cleanrl_checkout_errors_name_what_is_missing(tmp_path, monkeypatch) -> None:  # noqa: ANN001
    import pytest

    from perdpp.bench.errors import UserError
    from perdpp.bench.microbench import cleanrl

    monkeypatch.delenv("PERDPP_CLEANRL", raising=False)
    assert cleanrl.checkout() is None
    monkeypatch.setenv("PERDPP_CLEANRL", str(tmp_path))
    with pytest.raises(UserError, match="not a CleanRL checkout: it needs cleanrl/dqn.py"):
        cleanrl.checkout()
    _fake_dqn_py(tmp_path, "raise SystemExit('boom: no tyro')\n")
    monkeypatch.setenv("PERDPP_CLEANRL_PYTHON", str(tmp_path / "nope"))
    with pytest.raises(UserError, match="PERDPP_CLEANRL_PYTHON=.* is not a file"):
        cleanrl.checkout()
    monkeypatch.delenv("PERDPP_CLEANRL_PYTHON")
    with pytest.raises(UserError, match=r"dqn.py failed \(exit 1\): boom: no tyro"):
        cleanrl._theirs(cleanrl.checkout(), 5000)


def test_cleanrl_settings_are_the_presets_at_a_shorter_budget() -> None:
    from perdpp.bench.grid import load_preset
    from perdpp.bench.microbench import cleanrl

    st = cleanrl.settings(50000)
    preset = load_preset("cleanrl-dqn").set
    assert {k: v for k, v in st.items() if k in preset and k not in ("train.epochs", "agent.eps_decay_steps")} == {
        k: v for k, v in preset.items() if k not in ("train.epochs", "agent.eps_decay_steps")
    }
    assert st["train.epochs"] == 10 and st["agent.eps_decay_steps"] == 25000 and st["env.map"] == "CartPole-v1"


def test_cleanrl_page_renders_ratios_and_the_env_bound() -> None:
    from perdpp.bench.microbench import cleanrl

    ours = {**_m(30000), "env_steps": 500000}
    ours["timing"] = {**ours["timing"], "env_s": 5.0}  # 10 us per seed-step
    data = {
        "cleanrl dqn.py": [{"steps_per_s": 4000.0, "wall_s": 15.0}],
        "dqn S=10": [ours],
        "budget": [{"steps": 50000}],
    }
    text = cleanrl.page(data, quick=True)
    assert "| dqn S=10 | 30,000 | 7.50 |" in text and ">= 10x | no |" in text
    assert "| dqn S=10 | 2.60 | 5.00 |" in text and "| 25.0x |" in text  # (1/4000 s) / 10 us
    assert "No CleanRL checkout" not in text
    assert "No CleanRL checkout" in cleanrl.page({"dqn S=10": [ours], "budget": [{"steps": 50000}]}, quick=True)
