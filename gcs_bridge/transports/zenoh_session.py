"""Opening a zenoh session the project's way: explicit mode and endpoints, multicast scouting off unless
asked, errors as one sentence. Shared by the bridge (`gcs_bridge.zenoh_link`), the simulator
(`sim_vehicle.truth_zenoh`) and tools/; it knows nothing about the controller.

Modes (zenoh 1.x): ``peer`` (default; connects to ``connect`` endpoints and keeps retrying in the
background, so it starts even when the router is not up yet), ``client`` (talks only through one
router; zenoh refuses to open a client session when no router answers), ``router`` (routes for
others; needs ``listen`` endpoints). Endpoints are zenoh locators, ``tcp/127.0.0.1:7447``.
A peer or client listens on nothing unless ``listen`` is given (zenoh's own default for a peer is
``tcp/[::]:0``, every interface).

Security is zenoh's own (docs/zenoh.md, "Security"): ``tls/HOST:PORT`` endpoints checked against
``tls_root_ca``; with ``tls_certificate``/``tls_private_key`` the session also shows a certificate
(mutual TLS; a router listens with them); ``user``/``password`` authenticate to a router whose
``usrpwd`` dictionary knows them; ``config_file`` starts from a whole zenoh JSON5 file (a router's
access control). Missing files are one sentence before zenoh is asked.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import zenoh

MODES = ("peer", "client", "router")
_ENDPOINT = re.compile(r"[a-z][a-z0-9+-]*/\S+")


class ZenohSessionError(Exception):
    """A zenoh session cannot be configured or opened; the message is one sentence."""


def _one_sentence(exc: BaseException) -> str:
    """zenoh's error text without the Rust source location (`` at /root/.cargo/...``)."""
    text = str(exc).strip()
    return re.sub(r"\s+at\s+/\S+?\.rs:\d+\.?", "", text).rstrip(". ") or type(exc).__name__


@dataclass(frozen=True)
class ZenohSettings:
    """How to join the zenoh network. ``multicast_scouting`` stays off in tests and CI (loopback only).
    ``reconnect_period_s``: the longest wait between attempts to (re)connect a ``connect`` endpoint
    (zenoh's default backs off 1 s → 4 s, so a restarted router was found up to 4 s late; here the
    attempts start at 0.1 s and back off to this)."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    reconnect_period_s: float = 0.5
    tls_root_ca: str = ""          # the CA certificate that signs the router's (and, with mTLS, everyone's)
    tls_certificate: str = ""      # this member's certificate and key: mutual TLS (a router: its own)
    tls_private_key: str = ""
    user: str = ""                 # user/password authentication to a router
    password: str = field(default="", repr=False)
    config_file: str = ""          # a zenoh JSON5 configuration these settings are applied on top of

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ZenohSessionError(f"zenoh mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))
        for endpoint in (*self.connect, *self.listen):
            if not isinstance(endpoint, str) or not _ENDPOINT.fullmatch(endpoint):
                raise ZenohSessionError(f"zenoh endpoint {endpoint!r} must look like tcp/HOST:PORT")
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            raise ZenohSessionError("zenoh client mode needs a --zenoh-connect router endpoint "
                                    "(multicast scouting is off)")
        if not 0.01 <= self.reconnect_period_s <= 60.0:
            raise ZenohSessionError("zenoh reconnect period must be between 0.01 and 60 s, "
                                    f"got {self.reconnect_period_s}")
        if self.mode == "router" and not self.listen:
            raise ZenohSessionError("zenoh router mode needs a --zenoh-listen endpoint, e.g. tcp/0.0.0.0:7447")
        self._check_security()

    def _check_security(self) -> None:
        for what, path in (("TLS CA certificate", self.tls_root_ca), ("TLS certificate", self.tls_certificate),
                           ("TLS private key", self.tls_private_key), ("zenoh configuration", self.config_file)):
            if path and not Path(path).is_file():
                raise ZenohSessionError(f"the {what} file {path} does not exist")
        if bool(self.tls_certificate) != bool(self.tls_private_key):
            raise ZenohSessionError("mutual TLS needs both --zenoh-tls-cert and --zenoh-tls-key")
        uses_tls = any(e.startswith("tls/") for e in self.connect)
        if uses_tls and not self.tls_root_ca and not self.config_file:
            raise ZenohSessionError("a tls/ endpoint needs --zenoh-tls-ca, the CA certificate that signed the "
                                    "router's certificate")
        if (self.tls_root_ca or self.tls_certificate) and not any(
                e.startswith("tls/") for e in (*self.connect, *self.listen)):
            raise ZenohSessionError("TLS files are given but no endpoint is tls/HOST:PORT")
        if bool(self.user) != bool(self.password):
            raise ZenohSessionError("zenoh authentication needs both --zenoh-user and --zenoh-password-file")
        if self.user and (":" in self.user or not self.user.isprintable()):
            raise ZenohSessionError(f"zenoh user name {self.user!r} must be printable and without ':'")

    def as_json(self) -> dict[str, Any]:
        """The zenoh JSON5 configuration these settings describe."""
        scouting: dict[str, Any] = {"multicast": {"enabled": self.multicast_scouting}}
        if not self.multicast_scouting:
            scouting["delay"] = 0      # nothing to wait for: open returns at once instead of after 500 ms
        period_ms = round(self.reconnect_period_s * 1000)
        retry = {"period_init_ms": min(100, period_ms), "period_max_ms": period_ms, "period_increase_factor": 2}
        doc: dict[str, Any] = {"mode": self.mode, "connect": {"endpoints": list(self.connect), "retry": retry},
                               "scouting": scouting}
        if self.listen or not self.config_file:     # a configuration file's own listen endpoints stay
            doc["listen"] = {"endpoints": list(self.listen)}
        tls: dict[str, Any] = {}
        if self.tls_root_ca:
            tls["root_ca_certificate"] = self.tls_root_ca
        if self.tls_certificate:
            side = "listen" if self.mode == "router" else "connect"
            tls |= {f"{side}_certificate": self.tls_certificate, f"{side}_private_key": self.tls_private_key,
                    "enable_mtls": True}
        transport: dict[str, Any] = {}
        if tls:
            transport["link"] = {"tls": tls}
        if self.user:
            transport["auth"] = {"usrpwd": {"user": self.user, "password": self.password}}
        if transport:
            doc["transport"] = transport
        return doc

    def config(self) -> zenoh.Config:
        import zenoh  # here, not at the top: a process that only parses its flags never loads the native module

        try:
            if not self.config_file:
                return zenoh.Config.from_json5(json.dumps(self.as_json()))
            config = zenoh.Config.from_file(self.config_file)
            for key, value in _leaves(self.as_json()):
                config.insert_json5(key, json.dumps(value))
            return config
        except zenoh.ZError as exc:
            raise ZenohSessionError(f"invalid zenoh configuration: {_one_sentence(exc)}") from None


def _leaves(doc: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """(slash path, value) of every non-dict value: what insert_json5 takes without replacing siblings.
    ``retry`` goes in whole: zenoh's default has none, and a key inside an absent one is "unknown"."""
    out: list[tuple[str, Any]] = []
    for key, value in doc.items():
        if isinstance(value, dict) and value and key != "retry":
            out += _leaves(value, f"{prefix}{key}/")
        else:
            out.append((f"{prefix}{key}", value))
    return out


def settings_from(mode: str = "peer", connect: Sequence[str] = (), listen: Sequence[str] = (),
                  multicast_scouting: bool = False, reconnect_period_s: float = 0.5, **security: str) -> ZenohSettings:
    """``security``: the ZenohSettings TLS, user/password and config_file fields."""
    return ZenohSettings(mode, tuple(connect), tuple(listen), multicast_scouting, reconnect_period_s, **security)


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a session; raises ZenohSessionError with one sentence (e.g. no router for a client)."""
    import zenoh

    config = settings.config()
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = ", ".join(settings.connect or settings.listen) or "the network"
        raise ZenohSessionError(f"cannot open a zenoh {settings.mode} session on {where}: "
                                f"{_one_sentence(exc)}") from None


def connected_routers(session: zenoh.Session) -> int:
    """How many routers the session is connected to right now."""
    import zenoh

    try:
        return len(session.info.routers_zid())
    except zenoh.ZError:
        return 0


def add_zenoh_arguments(parser: Any, *, default_mode: str = "peer") -> None:
    """``--zenoh-mode/--zenoh-connect/--zenoh-listen/--zenoh-multicast`` for a tool's argparse parser."""
    parser.add_argument("--zenoh-mode", default=default_mode, choices=MODES, help=f"zenoh mode ({default_mode})")
    parser.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                        help="zenoh endpoint to listen on (repeatable)")
    parser.add_argument("--zenoh-multicast", action="store_true", help="enable zenoh multicast scouting (off)")
    parser.add_argument("--zenoh-tls-ca", default="", metavar="FILE",
                        help="CA certificate to check a tls/ router endpoint against")
    parser.add_argument("--zenoh-tls-cert", default="", metavar="FILE", help="own certificate, for mutual TLS")
    parser.add_argument("--zenoh-tls-key", default="", metavar="FILE", help="own private key, for mutual TLS")
    parser.add_argument("--zenoh-user", default="", metavar="NAME", help="zenoh user/password authentication")
    parser.add_argument("--zenoh-password-file", default="", metavar="FILE",
                        help="file whose first line is the zenoh password (not on the command line: ps shows it)")


def read_password(path: str) -> str:
    """The first line of ``path``; ZenohSessionError (one sentence) when it cannot be read or is empty."""
    try:
        with open(path, encoding="utf-8") as f:
            password = f.readline().rstrip("\r\n")
    except OSError as exc:
        raise ZenohSessionError(f"cannot read the zenoh password file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ZenohSessionError(f"the zenoh password file {path} is not UTF-8 text") from None
    if not password:
        raise ZenohSessionError(f"the zenoh password file {path} has an empty first line")
    return password


def settings_from_args(args: Any) -> ZenohSettings:
    password_file = getattr(args, "zenoh_password_file", "")
    return settings_from(args.zenoh_mode, args.zenoh_connect, args.zenoh_listen, args.zenoh_multicast,
                         tls_root_ca=getattr(args, "zenoh_tls_ca", ""),
                         tls_certificate=getattr(args, "zenoh_tls_cert", ""),
                         tls_private_key=getattr(args, "zenoh_tls_key", ""),
                         user=getattr(args, "zenoh_user", ""),
                         password=read_password(password_file) if password_file else "")


__all__ = ["MODES", "ZenohSessionError", "ZenohSettings", "add_zenoh_arguments", "connected_routers", "open_session",
           "read_password", "settings_from", "settings_from_args"]
