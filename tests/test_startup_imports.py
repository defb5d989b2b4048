"""`gcs-bridge run` does not import what only other features use: each module named here is imported
lazily, where its feature needs it (the start-up target of issue 12, docs/benchmarks.md "Start-up").

The bridge runs in a subprocess (a fresh interpreter: this test process has imported everything) for a
moment on 127.0.0.1 and reports the modules it had loaded by then.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.sitl import free_udp_port

ROOT = Path(__file__).resolve().parent.parent

#: not on the run path: the subcommands and packages of other features, zenoh without --zenoh, the
#: scientific stack the paper and the tuner use, the CSV writer of --log
NOT_ON_THE_RUN_PATH = (
    "scipy", "matplotlib", "zenoh", "can", "dronecan", "csv",
    "gcs_bridge.tuning", "gcs_bridge.identification", "gcs_bridge.paper", "gcs_bridge.excite",
    "gcs_bridge.identify", "gcs_bridge.can_link", "gcs_bridge.testing", "sim_vehicle",
)

RUN_AND_LIST_MODULES = """
import json, sys
from gcs_bridge import cli
status = cli.main(sys.argv[1:])
print(json.dumps({"status": status, "modules": sorted(sys.modules)}))
"""


def modules_after_run(*extra: str) -> set[str]:
    args = ["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml",
            "--gcs", f"udpout:127.0.0.1:{free_udp_port()}", "--vehicle-link", f"udpin:127.0.0.1:{free_udp_port()}",
            "--duration", "0.3", *extra]
    done = subprocess.run([sys.executable, "-c", RUN_AND_LIST_MODULES, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["status"] == 0
    return set(report["modules"])


def loaded(modules: set[str], name: str) -> bool:
    return name in modules or any(m.startswith(name + ".") for m in modules)


def test_run_path_leaves_other_features_unloaded() -> None:
    modules = modules_after_run()
    assert "gcs_bridge.service" in modules and "protocols.mavlink.codec" in modules   # it did run
    assert [name for name in NOT_ON_THE_RUN_PATH if loaded(modules, name)] == []


def test_the_check_sees_a_feature_that_is_used(tmp_path: Path) -> None:
    """--log needs the CSV writer and the flight-log columns: the same check then finds them."""
    modules = modules_after_run("--log", str(tmp_path / "steps.csv"))
    assert loaded(modules, "csv") and loaded(modules, "gcs_bridge.identification")


def test_main_leaves_the_collector_as_it_found_it() -> None:
    """`main` turns the garbage collector off for the start-up only."""
    import gc

    from gcs_bridge.cli import main

    was = gc.isenabled()
    try:
        for start in (True, False):
            (gc.enable if start else gc.disable)()
            assert main(["run", "--vehicle", "no/such/vehicle.toml"]) == 2
            assert gc.isenabled() is start
    finally:
        (gc.enable if was else gc.disable)()
