"""Write docs/vehicle-state.md from the vehicle state table (gcs_bridge.core.vehicle_state)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.core.vehicle_state import markdown_table  # noqa: E402

HEADER = """# The vehicle state

Generated from `gcs_bridge/core/vehicle_state.py` by `tools/state_table.py`; a test keeps the two equal.

The bridge's state has four parts, each an enum, changed only by the rows below:

- **arming** — `disarmed` (zero thrust; the state at start) or `armed` (the controller drives the thrusters);
- **mode** — the PX4 main mode the GCS chose: `manual`, `position`, `offboard`, or `hold` (what PX4's AUTO
  modes mean here: zero twist, setpoints refused until another mode is chosen);
- **telemetry** — the vehicle link: `waiting` (nothing yet), `live`, `lost` (silent for longer than
  TLM_TIMEOUT);
- **setpoint** — the setpoint stream: `none`, `live`, `ramping` (silent for longer than SP_TIMEOUT: ν_d ramps
  to zero over SP_RAMP), `stopped` (ramp ended, ν_d = 0).

A trigger fires at most one row per part; a guard is judged on the state before the trigger; a
*refused* row answers the trigger (COMMAND_ACK TEMPORARILY_REJECTED, a STATUSTEXT) and changes nothing.
A trigger that no row names for a part leaves the part as it is (arming an armed vehicle, a setpoint
while the stream is live). What the bridge does on each transition — zero the thrusters, reset the
integral state z, tell the GCS — is in `BridgeCore._on_transition`.

"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(ROOT / "docs" / "vehicle-state.md"))
    args = parser.parse_args()
    Path(args.out).write_text(HEADER + markdown_table())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
