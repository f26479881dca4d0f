"""The fuzz targets of issue 13 on the harness of tests/fuzz_damage.py (its docstring says how
each score is judged, against the mcap library and python-zstandard, not the toolkit's reader).

Targets: >= 99.5 % of the messages in intact chunks recovered, >= 90 % of the intact messages
of damaged chunks, 0 invented. A fast subset runs on every test run; the full ~2,000 files
are marked slow.
"""

from __future__ import annotations

import pytest
from fuzz_damage import CATEGORIES, make_intact, run, table


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    # 300 s in 64 KiB chunks: the same layout as the writer's default, half the bytes per
    # file, so 2,000 reads fit the suite's time (tests/fuzz_damage.py runs any size)
    return make_intact(tmp_path_factory.mktemp("fuzz") / "intact.mcap", 300.0, chunk_size=64 * 1024)


def _check(scores) -> None:
    print("\n" + table(scores))
    for cat, s in scores.items():
        assert s.invented == 0, cat
        assert s.unreadable == 0, cat  # the head is never so damaged that nothing reads
        if s.intact_total:
            assert s.intact_got >= 0.995 * s.intact_total, cat
    dam = sum(s.damaged_intact_total for s in scores.values())
    got = sum(s.damaged_intact_got for s in scores.values())
    assert got >= 0.90 * dam


def test_fuzz_fast_subset(intact) -> None:
    scores = run(10 * len(CATEGORIES), seed=1, intact=intact)
    _check(scores)


@pytest.mark.slow
def test_fuzz_two_thousand_files(intact) -> None:
    scores = run(2000, seed=2, intact=intact)
    _check(scores)
