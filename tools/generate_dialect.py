"""Regenerate protocols/mavlink/generated/development.py from protocols/mavlink/definitions/ with
pymavlink's mavgen (Python 3, MAVLink 2). Run after updating the XML (and its SOURCE note)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFINITIONS = ROOT / "protocols" / "mavlink" / "definitions"
OUTPUT = ROOT / "protocols" / "mavlink" / "generated" / "development.py"


def generate(output: Path) -> None:
    """Run mavgen in a subprocess (it writes files and prints; nothing of it runs inside the packages)."""
    subprocess.run([sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3", "--wire-protocol=2.0",
                    "-o", str(output), str(DEFINITIONS / "development.xml")], check=True, cwd=DEFINITIONS,
                   stdout=subprocess.DEVNULL)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(OUTPUT))
    args = parser.parse_args()
    generate(Path(args.out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
