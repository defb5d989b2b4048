"""Opening a zenoh session the project's way: explicit mode and endpoints, multicast scouting off unless
asked, errors as one sentence. Shared by the bridge (`gcs_bridge.zenoh_link`), the simulator
(`sim_vehicle.truth_zenoh`) and tools/; it knows nothing about the controller.

Modes (zenoh 1.x): ``peer`` (default; connects to ``connect`` endpoints and keeps retrying in the
background, so it starts even when the router is not up yet), ``client`` (talks only through one
router; zenoh refuses to open a client session when no router answers), ``router`` (routes for
others; needs ``listen`` endpoints). Endpoints are zenoh locators, ``tcp/127.0.0.1:7447``.
A peer or client listens on nothing unless ``listen`` is given (zenoh's own default for a peer is
``tcp/[::]:0``, every interface).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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

    def as_json(self) -> dict[str, Any]:
        """The zenoh JSON5 configuration these settings describe."""
        scouting: dict[str, Any] = {"multicast": {"enabled": self.multicast_scouting}}
        if not self.multicast_scouting:
            scouting["delay"] = 0      # nothing to wait for: open returns at once instead of after 500 ms
        period_ms = round(self.reconnect_period_s * 1000)
        retry = {"period_init_ms": min(100, period_ms), "period_max_ms": period_ms, "period_increase_factor": 2}
        return {"mode": self.mode, "connect": {"endpoints": list(self.connect), "retry": retry},
                "listen": {"endpoints": list(self.listen)}, "scouting": scouting}

    def config(self) -> zenoh.Config:
        try:
            return zenoh.Config.from_json5(json.dumps(self.as_json()))
        except zenoh.ZError as exc:
            raise ZenohSessionError(f"invalid zenoh configuration: {_one_sentence(exc)}") from None


def settings_from(mode: str = "peer", connect: Sequence[str] = (), listen: Sequence[str] = (),
                  multicast_scouting: bool = False, reconnect_period_s: float = 0.5) -> ZenohSettings:
    return ZenohSettings(mode, tuple(connect), tuple(listen), multicast_scouting, reconnect_period_s)


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a session; raises ZenohSessionError with one sentence (e.g. no router for a client)."""
    config = settings.config()
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = ", ".join(settings.connect or settings.listen) or "the network"
        raise ZenohSessionError(f"cannot open a zenoh {settings.mode} session on {where}: "
                                f"{_one_sentence(exc)}") from None


def connected_routers(session: zenoh.Session) -> int:
    """How many routers the session is connected to right now."""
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


def settings_from_args(args: Any) -> ZenohSettings:
    return settings_from(args.zenoh_mode, args.zenoh_connect, args.zenoh_listen, args.zenoh_multicast)


__all__ = ["MODES", "ZenohSessionError", "ZenohSettings", "add_zenoh_arguments", "connected_routers", "open_session",
           "settings_from", "settings_from_args"]
