"""One line per target of the speed issue's table, printed by the bench script that measures it and
collected by `make bench` (tools/bench.py) into one table at the end of its output.

    report_target("control step, in bounds", "3.4× (171 k instr)", "50 k instr", "≤ 3×", met=False)

prints ``TARGET | control step, in bounds | 3.4× (171 k instr) | 50 k instr | ≤ 3× | missed``. A target
whose measurement could not be taken (a process did not start, a quick run skipped it) is reported with
``met=None`` and shows "not measured".
"""

from __future__ import annotations

import sys

PREFIX = "TARGET |"


def report_target(row: str, measured: str, floor: str, target: str, *, met: bool | None) -> None:
    verdict = "not measured" if met is None else ("met" if met else "missed")
    for text in (row, measured, floor, target):
        if "|" in text or "\n" in text:
            raise ValueError(f"a target field may not contain '|' or a newline: {text!r}")
    print(f"{PREFIX} {row} | {measured} | {floor} | {target} | {verdict}")
    sys.stdout.flush()


def collect_targets(output: str) -> list[tuple[str, ...]]:
    """The target lines of a bench script's output, as (row, measured, floor, target, verdict)."""
    rows: list[tuple[str, ...]] = []
    for line in output.splitlines():
        if line.startswith(PREFIX):
            fields = tuple(f.strip() for f in line[len(PREFIX):].split("|"))
            if len(fields) == 5:
                rows.append(fields)
    return rows


def targets_table(rows: list[tuple[str, ...]]) -> str:
    lines = ["| target row | measured | floor (same run) | target | verdict |", "|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in rows]
    return "\n".join(lines)
