from __future__ import annotations

import pytest

from perdpp.agents.seeds import parse_seeds, stream_seed


@pytest.mark.parametrize(
    "text,expected",
    [
        ("0-9", list(range(10))),
        ("0,3,5", [0, 3, 5]),
        ("0-2,7,10-11", [0, 1, 2, 7, 10, 11]),
        (" 4 ", [4]),
        ("3-3", [3]),
    ],
)
def test_parse_seeds(text: str, expected: list[int]) -> None:
    assert parse_seeds(text) == expected


@pytest.mark.parametrize("text", ["", "a", "1,,2", "5-3", "-1", "1-2-3", "0-3,2", "1.5"])
def test_parse_seeds_errors(text: str) -> None:
    with pytest.raises(ValueError, match="seeds"):
        parse_seeds(text)


def test_stream_seeds_depend_on_seed_and_stream_only() -> None:
    assert stream_seed(3, 1) == stream_seed(3, 1)
    assert len({stream_seed(s, k) for s in range(5) for k in range(5)}) == 25
