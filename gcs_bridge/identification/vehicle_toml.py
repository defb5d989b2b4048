"""The identified vehicle file: the base file's text with the identified values put in (pure: text in,
text out). Everything else — geometry, thrusters, limits, gains, the base file's comments — is kept;
each changed key gets a comment citing the log(s) and the 95 % interval, each term the data could not
identify keeps its base value with a comment saying so.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence

from gcs_bridge.identification.estimator import Identification
from gcs_bridge.identification.terms import overrides_for
from gcs_bridge.model import VehicleParams
from gcs_bridge.model.vehicle_file import parse_vehicle

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.]+)\s*\]\s*(#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[")


def _format(value: object) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_format(v) for v in value) + "]"
    assert isinstance(value, float | int)
    return f"{float(value):.6g}"


def _set_key(lines: list[str], table: str, key: str, value: str, comment: str) -> None:
    """Replace ``key = ...`` in [table] (or add it after the header, or add the table at the end)."""
    current = None
    header_at = None
    new_line = f"{key} = {value}"
    new_line = f"{new_line:<29}  # {comment}"
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m or _ARRAY_HEADER.match(line):
            current = m.group(1) if m else None
            if current == table:
                header_at = i
            continue
        if current == table and re.match(rf"^\s*{re.escape(key)}\s*=", line):
            lines[i] = new_line
            return
    if header_at is not None:
        lines.insert(header_at + 1, new_line)
    else:
        lines.extend(["", f"[{table}]", new_line])


def identified_vehicle_text(base_text: str, result: Identification, logs: Sequence[str]) -> str:
    """The new vehicle file. Raises ValueError if the values make no valid vehicle (checked by parsing
    the result as `load_vehicle` would)."""
    params: VehicleParams = result.params
    cited = ", ".join(logs)
    overrides = overrides_for(params, result.values())
    lines = base_text.splitlines()
    by_key = {e.term.key: e for e in result.estimates}
    for dotted, value in overrides.items():
        table, _, key = dotted.rpartition(".")
        estimate = by_key.get(dotted)
        if estimate is not None and estimate.identified:
            comment = f"identified from {cited}: ±{estimate.ci95:.3g} (95 %), base {estimate.term.base:.6g}"
        elif estimate is not None:
            comment = f"base value, not identified ({estimate.note})"
        elif dotted == "added_mass.scale":
            comment = "identified entries are absolute"
        elif dotted == "restoring.buoyancy_N":
            net = by_key["restoring.net_weight_N"]
            comment = (f"W − B = {net.value:.4g} N identified from {cited} (±{net.ci95:.2g}); W from the base file"
                       if net.identified else "base value (W − B not identified)")
        elif dotted == "restoring.r_B_m":
            comment = f"from the moment arm W r_G − B r_B identified from {cited}"
        else:
            comment = "base value"
        _set_key(lines, table, key, _format(value), comment)
    not_identified = [e.term.key for e in result.estimates if not e.identified]
    preface = [f"# Identified by `gcs-bridge identify` from {cited} (base: {params.path}).",
               f"# Actuator model fitted: lag {result.actuator.lag_s:g} s, delay {result.actuator.delay_samples:g} "
               "samples.",
               "# Kept at the base values (not identifiable from these logs): "
               + (", ".join(not_identified) if not_identified else "none") + ".", ""]
    text = "\n".join(preface + lines) + "\n"
    parse_vehicle(tomllib.loads(text), "the identified vehicle file")
    return text


def with_fragment(base_text: str, fragment_text: str, source: str) -> str:
    """``base_text`` with every key of the fragment's tables (e.g. `gcs-bridge tune`'s gains.toml:
    [controller.transformed] k_D, k_I, Lambda) put in, each with a comment citing ``source``; the rest
    of the file is kept. Raises ValueError (one sentence) for a fragment that is not TOML, holds keys
    outside a table, or makes no valid vehicle."""
    try:
        fragment = tomllib.loads(fragment_text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source} is not TOML ({exc})") from None
    lines = base_text.splitlines()
    changed = 0

    def put(table: str, values: dict[str, object]) -> None:
        nonlocal changed
        for key, value in values.items():
            if isinstance(value, dict):
                put(f"{table}.{key}" if table else key, value)
            elif not table:
                raise ValueError(f"{source}: key {key!r} is outside a table")
            elif isinstance(value, bool) or not isinstance(value, float | int | list):
                raise ValueError(f"{source}: {table}.{key} is not a number or a list of numbers")
            else:
                _set_key(lines, table, key, _format(value), f"from {source}")
                changed += 1

    put("", fragment)
    if not changed:
        raise ValueError(f"{source} holds no values")
    text = "\n".join(lines) + "\n"
    parse_vehicle(tomllib.loads(text), f"the vehicle file with {source}")
    return text


__all__ = ["identified_vehicle_text", "with_fragment"]
