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
