"""MAVLink 2 message signing for the vehicle's endpoint: the key and a parser that checks it.

The SITL imports nothing of ``links`` (docs/architecture.md), so this is its own copy of the
station's :mod:`links.signing`: two independent ends that must agree on the wire.

The key is 32 bytes, read from a file (64 hex digits, or 32 raw bytes) or derived
from a passphrase as MAVProxy's ``signing setup`` does (SHA-256 of the UTF-8 text).

With a key, :class:`SigningMAVLink` signs every frame it packs and accepts only
frames that carry a valid signature from a stream (``link_id``, system, component)
whose timestamp moves forward. Everything else is refused and counted by reason
(:data:`REJECT_REASONS`): an unsigned MAVLink 2 frame, any MAVLink 1 frame (a v1
downgrade would bypass signing, CVE-2020-10283), a wrong signature, or a replay (a
signed frame whose timestamp is not newer than the stream's last one). A refused
frame comes out of ``parse_buffer`` as ``BAD_DATA``.

Two differences from pymavlink's own check (``MAVLink.check_signature``), both
because an intruder without the key must not change the parser's state:

- the signature is verified *before* the stream's timestamp is recorded (pymavlink
  records it first, so one forged frame with a far-future timestamp made every later
  genuine frame of that stream look like a replay: a denial of service);
- frames with message ids this dialect does not know are checked too (pymavlink
  returns them before any signature check).
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

KEY_BYTES = 32
SIGNATURE_BYTES = 13
"""The signature block: link id (1), timestamp (6, 10 µs units since 2015), signature (6)."""
EPOCH_2015_S = 1420070400
REJECT_REASONS = ("unsigned", "mavlink1", "bad_signature", "replay")


class SigningKeyError(ValueError):
    """The signing key cannot be read or has the wrong form; the message names it."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of ``passphrase``: SHA-256 of its UTF-8 bytes (as MAVProxy)."""
    if not passphrase:
        raise SigningKeyError("signing passphrase '' is empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def key_from_file(path: str | Path) -> bytes:
    """The key in ``path``: 64 hex digits (whitespace ignored) or exactly 32 raw bytes."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {str(path)!r}: {exc.strerror or exc}") from None
    text = b"".join(data.split())
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == KEY_BYTES:
        return data
    raise SigningKeyError(
        f"signing key file {str(path)!r} holds {len(data)} bytes: expected "
        f"{2 * KEY_BYTES} hex digits or {KEY_BYTES} raw bytes"
    )


def load_key(key_file: str | Path | None, passphrase: str | None) -> bytes | None:
    """The key from a file or a passphrase (not both); None when neither is given."""
    if key_file and passphrase:
        raise SigningKeyError(
            f"give a signing key file ({str(key_file)!r}) or a passphrase, not both"
        )
    if key_file:
        return key_from_file(key_file)
    if passphrase is not None:
        return key_from_passphrase(passphrase)
    return None


def timestamp_now() -> int:
    """The signing timestamp of this instant: 10 µs units since 2015-01-01 UTC."""
    return int(max(0.0, time.time() - EPOCH_2015_S) * 100_000)


class SigningMAVLink(mavlink.MAVLink):
    """A pymavlink codec that signs and checks signatures when it has a key.

    Parameters
    ----------
    key
        The 32-byte key; None: plain MAVLink 2, nothing signed or checked.
    src_system, src_component
        Our address in the frames we pack.
    link_id
        The signing link id of the frames we pack.
    """

    def __init__(
        self, key: bytes | None, src_system: int = 0, src_component: int = 0, link_id: int = 0
    ) -> None:
        super().__init__(None, srcSystem=src_system, srcComponent=src_component)
        self.rejects = dict.fromkeys(REJECT_REASONS, 0)
        """Refused frames by reason (always zero without a key)."""
        if key is not None:
            if len(key) != KEY_BYTES:
                raise SigningKeyError(f"signing key of {len(key)} bytes: expected {KEY_BYTES}")
            self.signing.secret_key = bytes(key)
            self.signing.sign_outgoing = True
            self.signing.link_id = link_id
            self.signing.timestamp = timestamp_now()
            self.signing.allow_unsigned_callback = None

    def decode(self, msgbuf: bytearray) -> mavlink.MAVLink_message:
        """Decode one frame; with a key, refuse (``MAVError``) what is not properly signed."""
        if self.signing.secret_key is not None and msgbuf:
            if msgbuf[0] == mavlink.PROTOCOL_MARKER_V1:
                self._reject("mavlink1")
            if len(msgbuf) < 3 or not msgbuf[2] & mavlink.MAVLINK_IFLAG_SIGNED:
                self._reject("unsigned")
            msg_id = int.from_bytes(msgbuf[7:10], "little")
            if msg_id not in mavlink.mavlink_map and not self.check_signature(
                msgbuf, msgbuf[5], msgbuf[6]
            ):
                raise mavlink.MAVError(f"refused message id {msg_id}: bad signature")
        return super().decode(msgbuf)

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """True for a valid signature with a newer timestamp; counts the reason otherwise."""
        key = self.signing.secret_key
        assert key is not None, "check_signature without a key"
        if len(msgbuf) < SIGNATURE_BYTES + mavlink.HEADER_LEN_V2:
            self.rejects["bad_signature"] += 1
            return False
        if hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            self.rejects["bad_signature"] += 1
            return False
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        # A new stream may start at most a minute behind us (as pymavlink and PX4 allow).
        if (
            (timestamp <= last)
            if last is not None
            else (timestamp + 6_000_000 < self.signing.timestamp)
        ):
            self.rejects["replay"] += 1
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True

    def _reject(self, reason: str) -> None:
        self.rejects[reason] += 1
        raise mavlink.MAVError(f"refused a {reason} frame: signing is on")
