"""Make a MAVLink 2 signing key for the GCS link and print the exact lines each client needs.

    python tools/signing_key.py KEYFILE [--show]

Writes a random passphrase (one word of URL-safe ASCII, as MAVProxy takes it) to KEYFILE (mode 0600).
The 32-byte key is SHA-256 of the passphrase — MAVProxy's ``signing key PASSPHRASE`` derivation, which
the bridge uses for every key file (`protocols.mavlink.signing.key_from_text`) — so the same file serves
the bridge and MAVProxy. The shell lines read the file with ``$(cat KEYFILE)``; lines typed at a prompt
must hold the passphrase itself, so they are printed only with --show (it is a secret).
"""

from __future__ import annotations

import argparse
import os
import secrets
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocols.mavlink.signing import key_fingerprint, key_from_text  # noqa: E402


def client_lines(path: Path, passphrase: str, *, show: bool) -> list[str]:
    """What to paste where: shell lines that read ``path``, prompt/code lines with the passphrase."""
    quoted = shlex.quote(str(path))
    secret = passphrase if show else "<passphrase: rerun with --show>"
    key_hex = key_from_text(passphrase).hex() if show else "<key: rerun with --show>"
    return [
        "gcs-bridge (shell):",
        f"  gcs-bridge run ... --signing-key-file {quoted} --signing-state signing-state.json",
        "MAVProxy (shell; signs on the --master link, refuses unsigned input with allow_unsigned 0):",
        f"  mavproxy.py --master=udpin:127.0.0.1:14550 --cmd=\"signing key $(cat {quoted}); "
        "set allow_unsigned 0\"",
        "MAVProxy (at its prompt):",
        f"  signing key {secret}",
        "  (not `signing setup`: that also sends SETUP_SIGNING, which the bridge ignores)",
        "MAVSDK (Python, mavsdk 4.1): its gRPC API has no signing call; put MAVProxy in between:",
        f"  mavproxy.py --master=udpin:127.0.0.1:14550 --out=udpout:127.0.0.1:14540 --daemon "
        f"--cmd=\"signing key $(cat {quoted})\"",
        "  then in Python: await drone.connect(system_address=\"udpin://127.0.0.1:14540\")",
        "pymavlink:",
        f"  master.setup_signing(bytes.fromhex(\"{key_hex}\"), sign_outgoing=True)",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("keyfile")
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    parser.add_argument("--show", action="store_true", help="print the passphrase in the prompt lines (a secret)")
    args = parser.parse_args()
    path = Path(args.keyfile)
    if path.exists() and not args.force:
        print(f"signing-key: {path} exists; use --force to replace it", file=sys.stderr)
        return 2
    passphrase = secrets.token_urlsafe(24)          # 32 characters of [A-Za-z0-9_-], 192 bits
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    except OSError as exc:
        print(f"signing-key: cannot write {path} ({exc.strerror})", file=sys.stderr)
        return 2
    with os.fdopen(fd, "w") as f:
        f.write(passphrase + "\n")
    print(f"wrote {path} (mode 0600); key fingerprint {key_fingerprint(key_from_text(passphrase))}\n")
    print("\n".join(client_lines(path, passphrase, show=args.show)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
