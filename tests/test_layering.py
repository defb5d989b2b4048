"""The import rules of DESIGN.md §3, checked on the source: pure layers stay pure."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

IO_MODULES = {"socket", "asyncio", "time", "selectors", "threading", "subprocess", "can", "zenoh", "serial",
              "pymavlink.mavutil", "logging.handlers", "datetime"}
PURE = {
    "protocols": {"forbidden": IO_MODULES | {"gcs_bridge", "sim_vehicle"}},
    "gcs_bridge/model": {"forbidden": IO_MODULES | {"gcs_bridge.control", "gcs_bridge.allocation", "sim_vehicle",
                                                    "protocols"}},
    "gcs_bridge/control": {"forbidden": IO_MODULES | {"gcs_bridge.allocation", "sim_vehicle", "protocols"}},
    "gcs_bridge/allocation": {"forbidden": IO_MODULES | {"gcs_bridge.control", "sim_vehicle", "protocols"}},
    "sim_vehicle": {"forbidden": {"gcs_bridge.control", "gcs_bridge.allocation", "gcs_bridge.service",
                                  "gcs_bridge.cli", "gcs_bridge.core.assembly", "gcs_bridge.core.closed_loop"}},
}


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def _violations(package: str, forbidden: set[str]) -> list[str]:
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                found.append(f"{path.relative_to(ROOT)} imports {name}")
    return found


@pytest.mark.parametrize("package", sorted(PURE))
def test_layer_imports(package):
    if not (ROOT / package).exists():
        pytest.skip(f"{package} not present yet")
    assert _violations(package, PURE[package]["forbidden"]) == []


def test_the_checker_sees_a_violation(tmp_path, monkeypatch):
    bad = tmp_path / "pkg"
    bad.mkdir()
    (bad / "m.py").write_text("import asyncio\nfrom gcs_bridge.control import law\n")
    monkeypatch.setattr("tests.test_layering.ROOT", tmp_path)
    assert len(_violations("pkg", IO_MODULES | {"gcs_bridge.control"})) >= 2


SIM_MAY_IMPORT = ("gcs_bridge.model", "gcs_bridge.transports")


def test_the_simulator_knows_only_the_model_and_the_transports():
    """sim_vehicle may use the vehicle physics and the link helpers, nothing of the controller side."""
    found = []
    for path in sorted((ROOT / "sim_vehicle").rglob("*.py")):
        for name in _imports(path):
            if name.startswith("gcs_bridge") and name != "gcs_bridge" and not any(
                    name == allowed or name.startswith(allowed + ".") for allowed in SIM_MAY_IMPORT):
                found.append(f"{path.relative_to(ROOT)} imports {name}")
    assert found == []


def test_packages_never_import_tools():
    for package in ("gcs_bridge", "sim_vehicle", "protocols"):
        if (ROOT / package).exists():
            assert _violations(package, {"tools"}) == []
