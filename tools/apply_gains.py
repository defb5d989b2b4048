"""Put a vehicle-file fragment (`gcs-bridge tune`'s gains.toml) into a vehicle file, keeping the rest of
the file and its comments: ``python tools/apply_gains.py VEHICLE.toml gains.toml --out NEW.toml``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs_bridge.identification.vehicle_toml import with_fragment


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("vehicle", help="the vehicle file (e.g. the one `gcs-bridge identify` wrote)")
    p.add_argument("fragment", help="the fragment, e.g. out/tune/gains.toml")
    p.add_argument("--out", required=True, help="the new vehicle file (may be the same path as VEHICLE)")
    args = p.parse_args(argv)
    try:
        text = with_fragment(Path(args.vehicle).read_text(), Path(args.fragment).read_text(), args.fragment)
        Path(args.out).write_text(text)
    except (OSError, ValueError) as exc:
        print(f"apply_gains: {exc}", file=sys.stderr)
        return 2
    print(f"apply_gains: wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
