"""The elastic page's pre-registered step-length test and default-choosing rule, stated before any result."""

from __future__ import annotations

from perdpp.bench.leaderboard import elastic_rule
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    maps = ", ".join(elastic_rule.study_maps(page)) or "the experiment's maps"
    lines = [
        "## Pre-registered test: the mean step is large early and decreases over training",
        "",
        "The paper (section 3.4) observes a large average step early in training that decreases as the "
        "buffer fills. This test and the rule below were written before the runs; "
        "`perdpp.bench.leaderboard.elastic_rule` applies them, and nothing else on this page does.",
        "",
    ]
    lines += [f"{i}. {text}" for i, text in enumerate(elastic_rule.STEP_TEST, 1)]
    lines += ["", "## Rule that chooses the elastic defaults", "", f"Maps: {maps}.", ""]
    lines += [f"{i}. {text}" for i, text in enumerate(elastic_rule.DEFAULT_RULE, 1)]
    lines.append("")
    return lines
