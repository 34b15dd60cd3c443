"""MAVLink 2 message signing for the autopilot's links (the same settings as pymavlink's ``setup_signing``).

Key file: exactly 32 bytes of secret key, raw, or as 64 hexadecimal characters
(whitespace ignored). Make one and give the vehicle and the plant the same file::

    python -c "import os; open('mavlink.key', 'wb').write(os.urandom(32))"
    chmod 600 mavlink.key

(``head -c 32 /dev/urandom > mavlink.key`` does the same.) On ArduPilot, load the
key with the ground station's signing setup (MAVProxy ``signing setup``, Mission
Planner "Setup → Advanced → MAVLink Signing") or a SETUP_SIGNING message; pass the
file to ``autopilot run/check --signing-key`` and ``hil-plant --signing-key``.

With a key, every message we send is signed (MAVLink 2 signature: link id,
48-bit timestamp in 10 µs since 2015-01-01, SHA-256 truncated to 48 bits), and a
received message is accepted only with a valid signature and a timestamp newer
than the last one from the same (system, component, link); unsigned ones are
rejected unless ``allow_unsigned`` (then they are accepted and counted). Rejected
frames count as ``bad_frames`` on the link and in ``signing_stats``.
"""
from __future__ import annotations

import time
from pathlib import Path

__all__ = ["SigningError", "load_key", "configure", "signing_stats", "enable_on_link", "EPOCH_2015"]

EPOCH_2015 = 1420070400  #: 2015-01-01T00:00:00Z, the origin of MAVLink signing timestamps (s since 1970)


class SigningError(ValueError):
    """The key file is missing or not 32 bytes."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (raw bytes, or 64 hex characters)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningError(f"signing key {path}: {exc}") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", "replace").strip()
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        key = b""
    if len(key) != 32:
        raise SigningError(f"signing key {path}: expected 32 raw bytes or 64 hex characters "
                           f"(got {len(data)} bytes)")
    return key


def configure(mav, key: bytes | None, link_id: int = 0, allow_unsigned: bool = False, sign_outgoing: bool = True,
              initial_timestamp: int | None = None) -> None:
    """Set the signing state of a pymavlink ``MAVLink`` object (as ``mavutil.mavfile.setup_signing``)."""
    s = mav.signing
    if key is None:
        s.secret_key, s.sign_outgoing, s.allow_unsigned_callback, s.link_id = None, False, None, 0
        return
    if len(key) != 32:
        raise SigningError(f"a signing key has 32 bytes (got {len(key)})")
    s.secret_key = bytes(key)
    s.sign_outgoing = sign_outgoing
    s.link_id = int(link_id) & 0xFF
    s.allow_unsigned_callback = (lambda mav, msg_id: True) if allow_unsigned else (lambda mav, msg_id: False)
    if initial_timestamp is None:
        initial_timestamp = int((max(time.time(), EPOCH_2015) - EPOCH_2015) * 100_000)
    s.timestamp = max(s.timestamp, initial_timestamp)


def enable_on_link(link, key: bytes | None, link_id: int = 0, allow_unsigned: bool = False) -> None:
    """Signing on a :class:`~autopilot.io.mavlink_link.MavlinkLink` or ``FakeLink``: its encoder and its parser."""
    configure(link.mav, key, link_id, allow_unsigned, sign_outgoing=True)
    configure(link.parser.mav, key, link_id, allow_unsigned, sign_outgoing=False)


def signing_stats(mav) -> dict:
    s = mav.signing
    return {"signed_in": s.sig_count, "good": s.goodsig_count, "bad": s.badsig_count,
            "unsigned_accepted": s.unsigned_count, "rejected": s.reject_count}
