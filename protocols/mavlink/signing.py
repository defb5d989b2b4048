"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html), verified *first*.

A signed frame ends in 13 bytes: link_id (1), timestamp (6, little endian, 10 µs units since
2015-01-01 00:00 UTC) and signature (6) = the first 48 bits of SHA-256(secret_key ‖ the frame up to and
including the timestamp). pymavlink's own check records a stream's timestamp *before* it verifies the
signature, so one forged frame with a future timestamp locks the real sender out (research/
reliability-and-performance.md A1.2). `SignatureChecker` verifies the signature first and only then
compares and records the timestamp: a forged frame changes nothing.

Replay rules (the spec's): per stream (system, component, link_id) the timestamp must increase. The
checker keeps a *local timestamp*: the larger of the clock it is told (`advance_clock`, the shell's
system clock; at start and with every frame it signs) and every timestamp it accepted. A new stream is
accepted only if its timestamp is no more than one minute behind the local timestamp — so a capture
older than a minute never replays, even into a bridge that lost its state. The state (`timestamps`,
`newest`) is plain data so the shell can persist it; `save_due` says when (the spec: at least once a
minute, and here also on every new stream).

Keys match MAVProxy's: a key text is a passphrase whose SHA-256 (of its ASCII bytes) is the key — what
MAVProxy's ``signing key PASSPHRASE`` and ``~/.mavproxy/signing.keys`` do — or, explicitly marked,
``hex:`` and 64 hex digits used as the raw key. The shape of a text never decides.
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
RAW_KEY_PREFIX = "hex:"
#: the spec asks for at least once a minute; more often shortens what a crash can lose
STATE_SAVE_PERIOD = 5 * UNITS_PER_S


def timestamp_from_unix(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) of a Unix time."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * UNITS_PER_S))


def key_from_text(text: str) -> bytes:
    """The 32-byte secret a key text stands for. ``hex:`` + 64 hex digits is a raw key; anything else
    is a passphrase, hashed as MAVProxy and pymavlink users hash it: SHA-256 of its ASCII bytes.

    Surrounding whitespace (a file's newline) is ignored. Raises ValueError, with one sentence a person
    can act on, for a text MAVProxy could not use the same way: empty, non-ASCII, or with whitespace
    inside (MAVProxy's prompt and signing.keys take the passphrase as one word)."""
    text = text.strip()
    if text.lower().startswith(RAW_KEY_PREFIX):
        digits = text[len(RAW_KEY_PREFIX):]
        try:
            raw = bytes.fromhex(digits)
        except ValueError:
            raw = b""
        if len(raw) != KEY_LEN or len(digits) != 2 * KEY_LEN:
            raise ValueError(f"a raw signing key is {RAW_KEY_PREFIX} followed by {2 * KEY_LEN} hex digits")
        return raw
    if not text:
        raise ValueError("the signing passphrase is empty")
    if not text.isascii() or not text.isprintable():
        raise ValueError("the signing passphrase must be printable ASCII (MAVProxy hashes its ASCII bytes)")
    if any(c.isspace() for c in text):
        raise ValueError("the signing passphrase contains a space; MAVProxy takes a passphrase as one word, "
                         "so choose one without spaces")
    return hashlib.sha256(text.encode("ascii")).digest()


def looks_like_raw_key(text: str) -> bool:
    """True for 64 bare hex digits: used as a passphrase (as MAVProxy would), which a person may not
    expect; the shell says so."""
    text = text.strip()
    return len(text) == 2 * KEY_LEN and all(c in "0123456789abcdefABCDEF" for c in text)


def key_fingerprint(key: bytes) -> str:
    """A short name of a key that does not reveal it (SHA-256 of the key, 12 hex digits)."""
    return hashlib.sha256(key).hexdigest()[:12]


def is_signed(frame: bytes) -> bool:
    return len(frame) > 3 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


@dataclass
class SigningStats:
    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    too_old: int = 0   #: a new stream more than a minute behind the local timestamp (a replay, too)


@dataclass
class SignatureChecker:
    """Verifies signed MAVLink 2 frames with one secret key; see the module docstring."""

    key: bytes
    timestamps: dict[tuple[int, int, int], int] = field(default_factory=dict)
    newest: int = 0    #: the local timestamp (10 µs units since 2015)
    stats: SigningStats = field(default_factory=SigningStats)
    new_streams_unsaved: int = 0
    saved_at: int | None = None   #: local timestamp of the last `mark_saved`

    def __post_init__(self) -> None:
        if len(self.key) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key has {KEY_LEN} bytes, got {len(self.key)}")

    def advance_clock(self, timestamp: int) -> None:
        """The local clock says ``timestamp``; the local timestamp never goes back."""
        self.newest = max(self.newest, timestamp)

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
        if last is None:
            self.new_streams_unsaved += 1
        self.timestamps[stream] = timestamp
        self.newest = max(self.newest, timestamp)
        self.stats.accepted += 1
        return None

    def save_due(self) -> bool:
        """Whether the state should be written now: a stream is new since the last save, or
        `STATE_SAVE_PERIOD` of local time has passed (or it was never saved)."""
        return (self.new_streams_unsaved > 0 or self.saved_at is None
                or self.newest - self.saved_at >= STATE_SAVE_PERIOD)

    def mark_saved(self) -> None:
        self.new_streams_unsaved = 0
        self.saved_at = self.newest

    def state(self) -> dict[str, object]:
        """JSON-ready state to persist (so a restart cannot be fed old captures)."""
        return {"newest": self.newest, "streams": [[*k, v] for k, v in sorted(self.timestamps.items())]}

    @classmethod
    def from_state(cls, key: bytes, state: Mapping[str, Any]) -> SignatureChecker:
        """Restore `state()` (e.g. read back from JSON, shape unchecked); malformed state raises ValueError."""
        try:
            streams = {(int(s), int(c), int(link)): int(ts) for s, c, link, ts in state.get("streams", [])}
            return cls(key=key, timestamps=streams, newest=int(state.get("newest", 0)))
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"malformed signing state: {exc}") from None
