"""Straight-line scalar Python for the small fixed-size terms of one vehicle (the hot paths).

For one vehicle the model's terms are 6-vectors and sparse 6×6 matrices, where numpy spends its time in
per-call overhead (≈0.3–1 µs a call) rather than in arithmetic. Here a sparse linear or bilinear form is
written out once, at construction, as Python source with its nonzero coefficients as literals
(``t0 = 12.5 * a0 + -3.25 * a1 * b4``) and compiled: evaluating it costs a few tens of nanoseconds per
nonzero term and no call per operation. The coefficients are printed with ``repr`` (exact round trip),
so the compiled form computes the same products as the matrix form; only the order of the additions may
differ (the results agree to rounding, ~1e-16 relative).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Term = tuple[float, tuple[str, ...]]  # coefficient, the names multiplied by it


def sum_of_products(terms: Iterable[Term]) -> str:
    """Source of Σ c·x·y… over the terms with c ≠ 0 (``"0.0"`` when there is none). A unit coefficient is
    left out (multiplying by ±1 is exact)."""
    parts = []
    for c, names in terms:
        c = float(c)
        if c == 0.0:
            continue
        product = " * ".join(names)
        if c == 1.0:
            parts.append(product)
        elif c == -1.0:
            parts.append(f"-{product}" if len(names) == 1 else f"-({product})")
        else:
            parts.append(f"{c!r} * {product}")
    return " + ".join(parts) if parts else "0.0"


def linear_terms(matrix: Array, names: Sequence[str]) -> list[list[Term]]:
    """Row i of ``matrix @ x`` as terms, x named by ``names``."""
    return [[(float(matrix[i, j]), (names[j],)) for j in range(matrix.shape[1])] for i in range(matrix.shape[0])]


def compile_function(name: str, args: Sequence[str], body: Sequence[str]) -> Callable[..., Any]:
    """Compile ``def name(*args): body`` (body lines without indentation) in an empty namespace with only
    ``abs`` available; returns the function. The same source gives the same function object (compiled
    once: models and laws are rebuilt often, e.g. on every gain change, with the same coefficients)."""
    return _compiled(name, f"def {name}({', '.join(args)}):\n" + "".join(f"    {line}\n" for line in body))


@lru_cache(maxsize=256)
def _compiled(name: str, source: str) -> Callable[..., Any]:
    namespace: dict[str, Any] = {"__builtins__": {"abs": abs}}
    exec(compile(source, f"<straight-line {name}>", "exec"), namespace)  # source: names and float literals
    function: Callable[..., Any] = namespace[name]
    function.source = source  # type: ignore[attr-defined]  # kept for inspection and tests
    return function


def unpack(names: Sequence[str], source: str) -> str:
    """``a0, a1, a2 = source`` (a trailing comma for one name)."""
    return f"{', '.join(names)}{',' if len(names) == 1 else ''} = {source}"


_PACKERS: dict[int, Callable[..., bytes]] = {}


def array_of(values: list[float]) -> Array:
    """A new (writable) float64 array of a list of floats: for a few dozen values packing them into bytes
    and viewing those is about half the work of np.array's per-element type discovery."""
    pack = _PACKERS.get(len(values))
    if pack is None:
        pack = _PACKERS[len(values)] = struct.Struct(f"{len(values)}d").pack
    return np.frombuffer(bytearray(pack(*values)))
