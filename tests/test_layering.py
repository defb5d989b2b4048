"""The import rules of DESIGN.md §3, checked on the source: pure layers stay pure.

What the checker sees (`_imports`): every `import` / `from ... import` anywhere in a file (module level and
inside functions, `if TYPE_CHECKING:` blocks included), relative imports resolved to absolute names, and
string imports whose name is a literal: `importlib.import_module("x")` (also under an alias of importlib or
of `import_module`, with a literal `package=` for relative names) and `__import__("x")`. A dynamic import
whose name is not a literal cannot be checked, so it is itself a violation in the packages. What it cannot
see, by design: `exec`/`eval` of source text, `runpy`, `importlib.util.spec_from_file_location`, reaching
into `sys.modules` — none is used in the packages, and code that does any of these is caught in review, not
here. As a second, independent net, `test_pure_layers_at_runtime` imports every module of a pure layer in a
fresh interpreter and looks at what actually got loaded (this sees module-level imports however they were
spelled, but not those inside functions that have not run — the AST walk covers those).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import ROOT

FIRST_PARTY = ("gcs_bridge", "sim_vehicle", "protocols", "tools", "tests")
IO_MODULES = {"socket", "asyncio", "time", "selectors", "threading", "subprocess", "multiprocessing",
              "concurrent.futures", "can", "zenoh", "serial", "pymavlink.mavutil", "logging.handlers", "datetime"}
# the I/O shell: the top of gcs_bridge/ (named files) and the shared transports
SHELL = {"gcs_bridge.service", "gcs_bridge.cli", "gcs_bridge.can_link", "gcs_bridge.zenoh_link",
         "gcs_bridge.transports", "gcs_bridge.testing", "gcs_bridge.excite", "gcs_bridge.identify"}
DYNAMIC = "<dynamic import of a non-literal name>"


@dataclass(frozen=True)
class Rule:
    may: tuple[str, ...]  # the only first-party modules (and their submodules) the layer may import
    forbidden: frozenset[str] = frozenset()  # stdlib / third-party modules it must not import


RULES = {
    "protocols": Rule(("protocols",), frozenset(IO_MODULES)),
    "gcs_bridge/model": Rule(("gcs_bridge.model",), frozenset(IO_MODULES)),
    "gcs_bridge/control": Rule(("gcs_bridge.control", "gcs_bridge.model"), frozenset(IO_MODULES)),
    "gcs_bridge/allocation": Rule(("gcs_bridge.allocation", "gcs_bridge.model"), frozenset(IO_MODULES)),
    "gcs_bridge/core": Rule(("gcs_bridge.core", "protocols", "gcs_bridge.model", "gcs_bridge.control",
                             "gcs_bridge.allocation"), frozenset(IO_MODULES | SHELL)),
    # identification estimates from logs it is handed: the model and numpy/scipy, no links, no clocks
    "gcs_bridge/identification": Rule(("gcs_bridge.identification", "gcs_bridge.model"), frozenset(IO_MODULES | SHELL)),
    # neutral: the bridge and the simulator both use it, so it knows neither (I/O is its job)
    "gcs_bridge/transports": Rule(("gcs_bridge.transports", "protocols")),
    "sim_vehicle": Rule(("sim_vehicle", "gcs_bridge.model", "gcs_bridge.transports", "protocols")),
    # the tuning simulator, objective and search are pure; its command.py and report.py are its shell
    **{f"gcs_bridge/tuning/{m}.py": Rule(("gcs_bridge.tuning", "gcs_bridge.model", "gcs_bridge.control",
                                          "gcs_bridge.allocation", "gcs_bridge.core", "gcs_bridge.paper.runs",
                                          "protocols"), frozenset(IO_MODULES | SHELL))
       for m in ("sampled_loop", "objective", "search", "profiles", "chatter")},
    # gcs_bridge/__init__.py runs on every import of any gcs_bridge subpackage (from the core and from the
    # simulator too), so it must import nothing that those may not
    "gcs_bridge/__init__.py": Rule((), frozenset(IO_MODULES)),
}
PACKAGES = ("gcs_bridge", "sim_vehicle", "protocols")
# the top of gcs_bridge/: the I/O shell and nothing else (pure modules belong in core/ and below)
TOP_MODULES = {"__init__.py", "service.py", "can_link.py", "zenoh_link.py", "cli.py", "testing.py", "excite.py",
               "identify.py"}
SUBPACKAGES = {"core", "model", "control", "allocation", "transports", "paper", "identification", "tuning"}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(name: str, level: int, package: str) -> str:
    """The absolute name of `from <level dots><name> import ...` written in `package`."""
    if level == 0:
        return name
    base = package.split(".")[: len(package.split(".")) - (level - 1)] if package else []
    return ".".join([*base, *([name] if name else [])])


def _literal(node: ast.expr | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _imports(path: Path, root: Path | None = None) -> set[str]:
    root = ROOT if root is None else root
    module = _module_name(path, root) if path.is_relative_to(root) else path.stem
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    names: set[str] = set()
    importlib_aliases, import_module_aliases = {"importlib"}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
            importlib_aliases |= {a.asname for a in node.names if a.name == "importlib" and a.asname}
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node.module or "", node.level, package)
            if base:
                names.add(base)
            names |= {f"{base}.{a.name}" if base else a.name for a in node.names if a.name != "*"}
            if base == "importlib":
                import_module_aliases |= {a.asname or a.name for a in node.names if a.name == "import_module"}
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        is_import_module = (isinstance(f, ast.Attribute) and f.attr == "import_module"
                            and isinstance(f.value, ast.Name) and f.value.id in importlib_aliases) or (
            isinstance(f, ast.Name) and f.id in import_module_aliases)
        is_dunder = (isinstance(f, ast.Name) and f.id == "__import__") or (
            isinstance(f, ast.Attribute) and f.attr == "__import__")
        if not (is_import_module or is_dunder):
            continue
        name = _literal(node.args[0]) if node.args else _literal(
            next((k.value for k in node.keywords if k.arg == "name"), None))
        if name is None:
            names.add(DYNAMIC)
        elif is_import_module and name.startswith("."):
            anchor = node.args[1] if len(node.args) > 1 else next(
                (k.value for k in node.keywords if k.arg == "package"), None)
            anchor_name = package if isinstance(anchor, ast.Name) and anchor.id == "__package__" else _literal(anchor)
            if anchor_name is None:
                names.add(DYNAMIC)
            else:
                level = len(name) - len(name.lstrip("."))
                names.add(_resolve(name[level:], level, anchor_name))
        else:
            names.add(name)
    return names


def _matches(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


#: mavgen's output, byte for byte (tests/test_mavlink_dialect.py): vendored code like pymavlink's own dialects,
#: whose time/os imports serve pymavlink's send and signing helpers that the codec never calls
GENERATED = ("protocols/mavlink/generated/development.py",)


def _files(package: str, root: Path) -> list[Path]:
    target = root / package
    if target.is_file():
        return [target]
    return [p for p in sorted(target.rglob("*.py")) if p.relative_to(root).as_posix() not in GENERATED]


def _violations(package: str, forbidden: set[str] | frozenset[str], may: tuple[str, ...] | None = None,
                root: Path | None = None) -> list[str]:
    """`package` (a directory or a .py file under root) importing a `forbidden` module, a non-literal dynamic
    import, or — if `may` is given — any first-party module outside `may` (bare parents of an allowed
    module, e.g. `gcs_bridge` for `from gcs_bridge import model`, are fine)."""
    root = ROOT if root is None else root
    found = []
    for path in _files(package, root):
        for name in sorted(_imports(path, root)):
            bad = name == DYNAMIC or _matches(name, forbidden)
            if may is not None and name.split(".")[0] in FIRST_PARTY and not _matches(name, may):
                bad = bad or not any(p.startswith(name + ".") for p in may)
            if bad:
                found.append(f"{path.relative_to(root)} imports {name}")
    return found


@pytest.mark.parametrize("package", sorted(RULES))
def test_layer_imports(package):
    if not (ROOT / package).exists():
        pytest.skip(f"{package} not present yet")
    rule = RULES[package]
    assert _violations(package, rule.forbidden, rule.may) == []


def _layout_violations(root: Path) -> list[str]:
    top = root / "gcs_bridge"
    found = [f"gcs_bridge/{p.name}: not a shell module" for p in sorted(top.glob("*.py")) if p.name not in TOP_MODULES]
    found += [f"gcs_bridge/{p.name}/: unknown subpackage" for p in sorted(top.iterdir())
              if p.is_dir() and p.name != "__pycache__" and p.name not in SUBPACKAGES and any(p.rglob("*.py"))]
    return found


def test_the_top_of_gcs_bridge_is_only_the_shell():
    """Pure modules live in gcs_bridge/core (and model/control/allocation), never next to the shell."""
    assert _layout_violations(ROOT) == []


def test_packages_never_import_tools_or_tests():
    for package in PACKAGES:
        if (ROOT / package).exists():
            assert _violations(package, {"tools", "tests"}) == []


def test_only_tests_import_the_test_helper():
    """gcs_bridge/testing.py is for the test suite; nothing in the packages may depend on it."""
    found = [v for package in PACKAGES if (ROOT / package).exists()
             for v in _violations(package, {"gcs_bridge.testing"})]
    assert [v for v in found if not v.startswith("gcs_bridge/testing.py ")] == []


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


# what importing a pure layer may actually load: its allowed first-party modules, and none of these (the stdlib
# itself loads time, datetime and threading, so those are left to the source check above)
RUNTIME_IO = {"asyncio", "socket", "selectors", "subprocess", "zenoh", "can", "serial", "pymavlink.mavutil"}
RUNTIME_PROBE = """
import importlib, json, sys
failed = {}
for m in sys.argv[1:]:
    try:
        importlib.import_module(m)
    except Exception as exc:  # a module that does not import is its own tests' business, not layering's
        failed[m] = f"{type(exc).__name__}: {exc}"
print(json.dumps({"loaded": sorted(sys.modules), "failed": failed}))
"""


@pytest.mark.parametrize("package", ["protocols", "gcs_bridge/model", "gcs_bridge/control", "gcs_bridge/allocation",
                                     "gcs_bridge/core", "gcs_bridge/transports"])
def test_pure_layers_at_runtime(package):
    if not (ROOT / package).exists():
        pytest.skip(f"{package} not present yet")
    modules = [_module_name(p, ROOT) for p in _files(package, ROOT)]
    out = subprocess.run([sys.executable, "-c", RUNTIME_PROBE, *modules], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    probe = json.loads(out)
    loaded = probe["loaded"]
    for module, error in probe["failed"].items():
        warnings.warn(f"layering at runtime: {module} does not import ({error}); only its source was checked",
                      stacklevel=1)
    rule = RULES[package]
    bad_first_party = [m for m in loaded if m.split(".")[0] in FIRST_PARTY and not _matches(m, rule.may)
                       and not any(p.startswith(m + ".") for p in rule.may)]
    bad_io = [m for m in loaded if _matches(m, RUNTIME_IO)] if rule.forbidden else []
    assert bad_first_party == [] and bad_io == []


# ---------------------------------------------------------------------------------------------- the checker


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def test_the_checker_sees_a_violation(tmp_path, monkeypatch):
    bad = tmp_path / "pkg"
    bad.mkdir()
    (bad / "m.py").write_text("import asyncio\nfrom gcs_bridge.control import law\n")
    monkeypatch.setattr("tests.test_layering.ROOT", tmp_path)
    assert len(_violations("pkg", IO_MODULES | {"gcs_bridge.control"})) >= 2


def test_the_checker_sees_the_core_importing_io_the_shell_or_an_unlisted_layer(tmp_path):
    _tree(tmp_path, {"gcs_bridge/core/m.py": (
        "import numpy as np\nfrom gcs_bridge import model\nfrom gcs_bridge.control import law\n"
        "import protocols.mavlink\n"
        "def f():\n    from time import monotonic\n    from gcs_bridge.service import Service\n"
        "    import gcs_bridge.transports.udp\n    from gcs_bridge.paper import runs\n    import sim_vehicle\n")})
    rule = RULES["gcs_bridge/core"]
    assert sorted(_violations("gcs_bridge/core", rule.forbidden, rule.may, tmp_path)) == sorted(
        f"gcs_bridge/core/m.py imports {n}" for n in (
            "time", "time.monotonic", "gcs_bridge.service", "gcs_bridge.service.Service", "gcs_bridge.transports.udp",
            "gcs_bridge.paper", "gcs_bridge.paper.runs", "sim_vehicle"))


def test_the_checker_sees_the_transports_importing_the_bridge_or_the_simulator(tmp_path):
    _tree(tmp_path, {"gcs_bridge/transports/m.py": (
        "import asyncio\nimport zenoh\nfrom gcs_bridge.transports.udp import UdpLink\n"
        "from gcs_bridge.core.bridge import BridgeCore\nimport sim_vehicle.simulator\n")})
    rule = RULES["gcs_bridge/transports"]
    assert _violations("gcs_bridge/transports", rule.forbidden, rule.may, tmp_path) == [
        "gcs_bridge/transports/m.py imports gcs_bridge.core.bridge",
        "gcs_bridge/transports/m.py imports gcs_bridge.core.bridge.BridgeCore",
        "gcs_bridge/transports/m.py imports sim_vehicle.simulator"]


def test_the_checker_resolves_relative_imports(tmp_path):
    _tree(tmp_path, {"gcs_bridge/core/__init__.py": "from . import bridge\nfrom .. import service\n",
                     "gcs_bridge/core/bridge.py": "from .parameters import Settings\n"
                                                  "from ..zenoh_link import ZenohLink\n"})
    assert _imports(tmp_path / "gcs_bridge/core/bridge.py", tmp_path) == {
        "gcs_bridge.core.parameters", "gcs_bridge.core.parameters.Settings", "gcs_bridge.zenoh_link",
        "gcs_bridge.zenoh_link.ZenohLink"}
    rule = RULES["gcs_bridge/core"]
    assert _violations("gcs_bridge/core", rule.forbidden, rule.may, tmp_path) == [
        "gcs_bridge/core/__init__.py imports gcs_bridge.service",
        "gcs_bridge/core/bridge.py imports gcs_bridge.zenoh_link",
        "gcs_bridge/core/bridge.py imports gcs_bridge.zenoh_link.ZenohLink"]


def test_the_checker_sees_string_imports(tmp_path):
    _tree(tmp_path, {"gcs_bridge/model/m.py": (
        "import importlib\nimport importlib as il\nfrom importlib import import_module as im\n"
        "def f(name):\n    importlib.import_module('asyncio')\n    il.import_module('gcs_bridge.core.bridge')\n"
        "    im(name='socket')\n    __import__('zenoh')\n"
        "    importlib.import_module('.kinematics', 'gcs_bridge.model')\n"
        "    importlib.import_module('..control', __package__)\n    importlib.import_module(name)\n")})
    assert _imports(tmp_path / "gcs_bridge/model/m.py", tmp_path) >= {
        "asyncio", "gcs_bridge.core.bridge", "socket", "zenoh", "gcs_bridge.model.kinematics", "gcs_bridge.control",
        DYNAMIC}
    rule = RULES["gcs_bridge/model"]
    assert _violations("gcs_bridge/model", rule.forbidden, rule.may, tmp_path) == [
        f"gcs_bridge/model/m.py imports {n}" for n in (
            DYNAMIC, "asyncio", "gcs_bridge.control", "gcs_bridge.core.bridge", "socket", "zenoh")]


def test_the_checker_sees_the_packages_importing_tools_tests_or_the_test_helper(tmp_path):
    _tree(tmp_path, {"sim_vehicle/m.py": "import tools.fleet\nfrom tests.sitl import PY\n",
                     "gcs_bridge/service.py": "from gcs_bridge.testing import FakeClock\n",
                     "gcs_bridge/testing.py": "import gcs_bridge.testing\n"})
    assert _violations("sim_vehicle", {"tools", "tests"}, root=tmp_path) == [
        "sim_vehicle/m.py imports tests.sitl", "sim_vehicle/m.py imports tests.sitl.PY",
        "sim_vehicle/m.py imports tools.fleet"]
    assert _violations("gcs_bridge", {"gcs_bridge.testing"}, root=tmp_path) == [
        "gcs_bridge/service.py imports gcs_bridge.testing",
        "gcs_bridge/service.py imports gcs_bridge.testing.FakeClock",
        "gcs_bridge/testing.py imports gcs_bridge.testing"]


def test_the_checker_sees_a_pure_module_at_the_top_of_gcs_bridge(tmp_path):
    _tree(tmp_path, {"gcs_bridge/__init__.py": "", "gcs_bridge/service.py": "", "gcs_bridge/setpoints.py": "",
                     "gcs_bridge/core/bridge.py": "", "gcs_bridge/brain/x.py": "", "gcs_bridge/__pycache__/a.pyc": ""})
    assert _layout_violations(tmp_path) == ["gcs_bridge/setpoints.py: not a shell module",
                                            "gcs_bridge/brain/: unknown subpackage"]
