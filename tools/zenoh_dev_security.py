"""A development CA, certificates, passwords and the secured router configuration for a zenoh fleet
(docs/zenoh.md, "Security"). For development and tests only: keys are unencrypted files, the CA
lives next to them, and the passwords are random.

    python tools/zenoh_dev_security.py OUT_DIR --vehicle rov1 --vehicle ship1 \\
        --controller planner=rov1 --controller joy --dashboard fleet [--mtls] [--listen tls/127.0.0.1:7447]

Writes into OUT_DIR:

- ``ca.pem`` (the CA certificate every member trusts) and ``ca.key``;
- ``router.pem``/``router.key`` (names ``localhost`` and ``127.0.0.1``), and per member
  ``<name>.pem``/``<name>.key`` with the member's name as common name (used with ``--mtls``);
- ``<name>.password`` (one line) and ``users.txt`` (the router's ``user:password`` dictionary);
- ``router.json5``: the router's whole configuration (TLS, authentication, access control), for
  ``tools/zenoh_router.py --config`` or ``zenohd -c``;
- ``flags/<name>``: the ``--zenoh-*`` arguments that member passes (one per line).

Members: ``bridge-<vehicle>`` per vehicle, each controller and each dashboard. Needs the
``cryptography`` package (a dev dependency: ``pip install -e '.[dev]'``).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.transports.zenoh_security import ALL_VEHICLES, FleetRoles, router_security  # noqa: E402
from protocols.zenoh_schema import SchemaError  # noqa: E402

VALID_DAYS = 30


def _write_private(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    path.chmod(0o600)


def make_certificates(out: Path, names: Sequence[str]) -> None:
    """``ca.pem``/``ca.key``, ``router.pem``/``router.key`` and ``<name>.pem``/``<name>.key`` in ``out``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC)

    def key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
        return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption())

    def subject(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = subject("gcs-bridge development CA")
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (out / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    _write_private(out / "ca.key", key_pem(ca_key))

    def issue(name: str, server: bool) -> None:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (x509.CertificateBuilder().subject_name(subject(name)).issuer_name(ca_name)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
        alt: list[x509.GeneralName] = [x509.DNSName(name if not server else "localhost")]
        if server:
            alt.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
        builder = builder.add_extension(x509.SubjectAlternativeName(alt), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        (out / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_private(out / f"{name}.key", key_pem(key))

    issue("router", server=True)
    for name in names:
        issue(name, server=False)


def write_setup(out: Path, roles: FleetRoles, listen: str, mutual_tls: bool = False) -> dict[str, list[str]]:
    """Everything in the module docstring; returns each member's ``--zenoh-*`` flags."""
    out.mkdir(parents=True, exist_ok=True)
    names = roles.users()
    make_certificates(out, names)
    passwords = {name: secrets.token_urlsafe(18) for name in names}
    for name, password in passwords.items():
        _write_private(out / f"{name}.password", (password + "\n").encode())
    _write_private(out / "users.txt", "".join(f"{n}:{p}\n" for n, p in passwords.items()).encode())
    config = {"mode": "router", "listen": {"endpoints": [listen]},
              "scouting": {"multicast": {"enabled": False}},
              **router_security(roles, root_ca=str(out / "ca.pem"), certificate=str(out / "router.pem"),
                                private_key=str(out / "router.key"), user_dictionary=str(out / "users.txt"),
                                mutual_tls=mutual_tls)}
    (out / "router.json5").write_text(json.dumps(config, indent=2) + "\n")
    (out / "flags").mkdir(exist_ok=True)
    flags: dict[str, list[str]] = {}
    for name in names:
        member = ["--zenoh-mode", "client", "--zenoh-connect", listen, "--zenoh-tls-ca", str(out / "ca.pem"),
                  "--zenoh-user", name, "--zenoh-password-file", str(out / f"{name}.password")]
        if mutual_tls:
            member += ["--zenoh-tls-cert", str(out / f"{name}.pem"), "--zenoh-tls-key", str(out / f"{name}.key")]
        flags[name] = member
        (out / "flags" / name).write_text("".join(f"{a}\n" for a in member))
    return flags


def _controller(text: str) -> tuple[str, tuple[str, ...]]:
    name, _, vehicles = text.partition("=")
    return name, tuple(v for v in vehicles.split(",") if v) or (ALL_VEHICLES,)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="zenoh_dev_security", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="directory to write into")
    parser.add_argument("--vehicle", action="append", default=[], required=True, help="a vehicle (repeatable)")
    parser.add_argument("--controller", action="append", default=[], metavar="NAME[=VEHICLE,...]",
                        help="a controller and the vehicles it may command (default all; repeatable)")
    parser.add_argument("--dashboard", action="append", default=[], metavar="NAME", help="a read-only member")
    parser.add_argument("--listen", default="tls/127.0.0.1:7447", help="the router's endpoint (tls/127.0.0.1:7447)")
    parser.add_argument("--mtls", action="store_true", help="mutual TLS: members show their certificates too")
    args = parser.parse_args(argv)
    if not args.listen.startswith("tls/"):
        print(f"zenoh_dev_security: --listen must be a tls/ endpoint, got {args.listen!r}", file=sys.stderr)
        return 2
    try:
        roles = FleetRoles(tuple(args.vehicle), dict(map(_controller, args.controller)), tuple(args.dashboard))
        flags = write_setup(args.out, roles, args.listen, args.mtls)
    except SchemaError as exc:
        print(f"zenoh_dev_security: {exc}", file=sys.stderr)
        return 2
    except ImportError:
        print("zenoh_dev_security: needs the cryptography package (pip install -e '.[dev]')", file=sys.stderr)
        return 2
    print(f"wrote a development CA, certificates and router.json5 for {', '.join(flags)} into {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
