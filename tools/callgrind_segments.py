"""Instructions per call, counted by valgrind's callgrind: a measure that does not move with the load of
a shared machine (wall-clock medians there move by 2-5x between runs; instruction counts by < 1 %).

A bench script calls `instructions_per_call(cases, calls)`. Outside valgrind this re-runs the script
under ``valgrind --tool=callgrind`` with a marker: callgrind dumps its counters each time the process
calls ``os.getppid`` (``--dump-before=os_getppid*``), so each case runs ``calls`` times between two
markers and its segment's instruction count, less that of an empty case, divided by ``calls`` is the
count per call. Inside valgrind the same call runs the segments and exits. Instructions are not time
(a cache miss or a slow numpy call costs more per instruction), so this is a cross-check of the ratios,
not a replacement for the medians.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

INSIDE = "BENCH_INSIDE_CALLGRIND"


def available() -> bool:
    return shutil.which("valgrind") is not None


def _segments(out_file: Path) -> list[int]:
    parts = sorted(out_file.parent.glob(out_file.name + ".*"), key=lambda p: int(p.suffix[1:]))
    counts = []
    for part in parts:
        for line in part.read_text().splitlines():
            if line.startswith("summary:"):
                counts.append(int(line.split()[1]))
                break
    return counts


def instructions_per_call(cases: dict[str, Callable[[], object]], calls: int) -> dict[str, float] | None:
    """name -> instructions per call (None outside valgrind when valgrind is not installed). The script
    must build ``cases`` the same way on every run (it runs twice: once outside, once under valgrind)."""
    names = ["(empty)", *cases]
    functions: list[Callable[[], object]] = [lambda: None, *cases.values()]
    if os.environ.get(INSIDE):
        for fn in functions:                      # warm-up outside the segments
            for _ in range(20):
                fn()
        os.getppid()
        for fn in functions:
            for _ in range(calls):
                fn()
            os.getppid()
        sys.exit(0)
    if not available():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out_file = Path(tmp) / "callgrind.out"
        run = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_file}",
                              "--dump-before=os_getppid*", "--dump-instr=no", sys.executable, *sys.argv],
                             env={**os.environ, INSIDE: "1"}, capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"the run under callgrind failed: {run.stderr.strip()[-2000:]}")
        counts = _segments(out_file)[1:1 + len(names)]   # the first dump is the start-up
    if len(counts) != len(names):
        raise RuntimeError(f"callgrind gave {len(counts)} segments for {len(names)} cases")
    empty = counts[0]
    return {name: (count - empty) / calls for name, count in zip(names[1:], counts[1:], strict=True)}
