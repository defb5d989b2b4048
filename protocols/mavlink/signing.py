"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html), verified *first*.

A signed frame ends in 13 bytes: link_id (1), timestamp (6, little endian, 10 µs units since
2015-01-01 00:00 UTC) and signature (6) = the first 48 bits of SHA-256(secret_key ‖ the frame up to and
including the timestamp). pymavlink's own check records a stream's timestamp *before* it verifies the
signature, so one forged frame with a future timestamp locks the real sender out (research/
reliability-and-performance.md A1.2). `SignatureChecker` verifies the signature first and only then
compares and records the timestamp: a forged frame changes nothing.

Replay rule (the spec's): per stream (system, component, link_id) the timestamp must increase; a new
stream is accepted only if its timestamp is no older than one minute before the newest timestamp seen.
The state (`timestamps`, `newest`) is plain data so the shell can persist it across restarts.
"""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
EPOCH_2015_UNIX_S = 1420070400
UNITS_PER_S = 100_000                 # 10 µs
NEW_STREAM_WINDOW = 60 * UNITS_PER_S  # one minute, as the spec says
KEY_LEN = 32


def timestamp_from_unix(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) of a Unix time."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * UNITS_PER_S))


def key_from_text(text: str) -> bytes:
    """A 32-byte secret from 64 hex digits, or from a passphrase as MAVProxy's ``signing setup``
    derives it (SHA-256 of the passphrase). Raises ValueError for an empty text."""
    text = text.strip()
    if not text:
        raise ValueError("a signing key must not be empty")
    try:
        raw = bytes.fromhex(text)
        if len(raw) == KEY_LEN:
            return raw
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


def is_signed(frame: bytes) -> bool:
    return len(frame) > 3 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


@dataclass
class SigningStats:
    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    too_old: int = 0


@dataclass
class SignatureChecker:
    """Verifies signed MAVLink 2 frames with one secret key; see the module docstring."""

    key: bytes
    timestamps: dict[tuple[int, int, int], int] = field(default_factory=dict)
    newest: int = 0
    stats: SigningStats = field(default_factory=SigningStats)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key has {KEY_LEN} bytes, got {len(self.key)}")

    def check(self, frame: bytes) -> str | None:
        """None if ``frame`` (one whole MAVLink 2 frame) is authentic and fresh, else the reason:
        "unsigned", "bad signature", "replayed" or "too old". Only an accepted frame changes state."""
        if not is_signed(frame) or len(frame) < 12 + SIGNATURE_LEN:
            self.stats.unsigned += 1
            return "unsigned"
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            self.stats.bad_signature += 1
            return "bad signature"
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[5], frame[6], frame[-SIGNATURE_LEN])
        last = self.timestamps.get(stream)
        if last is not None and timestamp <= last:
            self.stats.replayed += 1
            return "replayed"
        if last is None and timestamp + NEW_STREAM_WINDOW < self.newest:
            self.stats.too_old += 1
            return "too old"
        self.timestamps[stream] = timestamp
        self.newest = max(self.newest, timestamp)
        self.stats.accepted += 1
        return None

    def state(self) -> dict[str, object]:
        """JSON-ready state to persist (so a restart cannot be fed old captures)."""
        return {"newest": self.newest, "streams": [[*k, v] for k, v in sorted(self.timestamps.items())]}

    @classmethod
    def from_state(cls, key: bytes, state: Mapping[str, Any]) -> SignatureChecker:
        """Restore `state()` (e.g. read back from JSON, shape unchecked); malformed state raises ValueError."""
        try:
            streams = {(int(s), int(c), int(link)): int(ts) for s, c, link, ts in state.get("streams", [])}
            return cls(key=key, timestamps=streams, newest=int(state.get("newest", 0)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"malformed signing state: {exc}") from None
