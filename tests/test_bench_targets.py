"""The target lines of the bench scripts reach `make bench`'s closing table intact."""

from __future__ import annotations

import contextlib
import io

import pytest

from tools.bench_targets import collect_targets, report_target, targets_table


def test_reported_targets_are_collected_with_their_verdicts() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        print("| some | markdown |")
        report_target("control step, in bounds", "3.4× (171 k instr)", "50 k instr", "≤ 3×", met=False)
        report_target("start-up", "0.71 s wall", "0.07 s", "≤ 1 s", met=True)
        report_target("fleet", "—", "—", "measured", met=None)
    rows = collect_targets(out.getvalue())
    assert rows == [("control step, in bounds", "3.4× (171 k instr)", "50 k instr", "≤ 3×", "missed"),
                    ("start-up", "0.71 s wall", "0.07 s", "≤ 1 s", "met"),
                    ("fleet", "—", "—", "measured", "not measured")]
    table = targets_table(rows).splitlines()
    assert len(table) == 5 and table[3].endswith("| met |")


def test_a_field_that_would_break_the_table_is_refused() -> None:
    with pytest.raises(ValueError, match="may not contain"):
        report_target("p50 | p99", "1", "2", "3", met=True)
