"""MAVLink 2 signing: key files, timestamps and a parser that verifies before it records.

Optional MAVLink 2 signing (:meth:`Link.setup_signing`) uses pymavlink's frame format
and SHA-256 signatures, with two corrections: the signature is verified *before* a
frame's timestamp is recorded for its stream (pymavlink records it first, so one forged
frame with a far-future timestamp locks the genuine sender out as a "replay"), and
outgoing timestamps follow a :class:`SigningClock` (10 us units since 2015-01-01, never
going back within a run, optionally persisted across restarts) instead of only +1 per
message, which falls behind real time and gets a long-running service rejected by a
peer that joins later. Key files: :func:`open_signing_key`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

SIGNING_EPOCH = 1420070400  # 2015-01-01 UTC: signing timestamps count 10 us from here
TS_PER_S = 100_000  # signing timestamp units per second
TS_SAVE_S = 10.0  # the persisted signing timestamp is rewritten this often ...
TS_RESERVE_S = 30.0  # ... as "now + this", so a restart never reuses a timestamp


class SigningKeyError(ValueError):
    """A signing key file that must not be used (mode, format); the text names the file."""


def parse_signing_key(raw: bytes) -> tuple[bytes, str]:
    """The 32-byte key in a key file's contents, and which format it was in.

    - ``hex``: 64 hexadecimal characters (surrounding whitespace ignored): the key itself;
    - ``raw``: exactly 32 bytes that are not all printable text: the key itself;
    - ``passphrase``: anything else, one line of text (the trailing newline dropped): the
      key is SHA-256 of it, exactly what MAVProxy's ``signing setup PASSPHRASE`` and
      ``signing key PASSPHRASE`` use (its ``passphrase_to_key``).
    """
    text = raw.strip()
    if len(text) == 64:
        with contextlib.suppress(ValueError, UnicodeDecodeError):
            return bytes.fromhex(text.decode("ascii")), "hex"
    printable = all(32 <= b < 127 for b in raw)
    if len(raw) == 32 and not printable:
        return raw, "raw"
    phrase = raw.rstrip(b"\r\n")
    if not phrase or b"\n" in phrase or not all(32 <= b < 127 for b in phrase):
        raise ValueError(
            "signing key must be 32 raw bytes, 64 hex characters or a one-line ASCII passphrase"
        )
    return hashlib.sha256(phrase).digest(), "passphrase"


def load_signing_key(path: str) -> bytes:
    """The 32-byte signing key in ``path`` (:func:`parse_signing_key`); no mode check."""
    with open(path, "rb") as f:
        raw = f.read()
    try:
        return parse_signing_key(raw)[0]
    except ValueError as exc:
        raise SigningKeyError(f"{path}: {exc}") from None


def open_signing_key(path: str) -> tuple[bytes, str]:
    """The key and its format from ``path``, refusing a file others could read or change.

    A regular file is required whose mode has no world-read, group-write or world-write
    bit (0600, 0400 or 0640 for ``root:autopilot``); anything else is a
    :class:`SigningKeyError` naming the file and its mode. OSError if it cannot be read.
    """
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as f:  # fstat the file we read: no check-then-open race
        st = os.fstat(f.fileno())
        mode = stat.S_IMODE(st.st_mode)
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"signing key file {path} is not a regular file")
        if mode & 0o026:
            who = []
            if mode & 0o004:
                who.append("world-readable")
            if mode & 0o022:
                who.append("group/world-writable")
            raise SigningKeyError(
                f"signing key file {path} has mode {mode:04o} ({', '.join(who)}): "
                f"refusing to start; chmod 600 {path} (or 640 with the service's group)"
            )
        raw = f.read()
    try:
        return parse_signing_key(raw)
    except ValueError as exc:
        raise SigningKeyError(f"signing key file {path}: {exc}") from None


def key_fingerprint(key: bytes) -> str:
    """A short, non-secret identifier of a key, to compare both ends in the logs."""
    return hashlib.sha256(b"auv-autopilot-fingerprint" + key).hexdigest()[:12]


def signature_state(msg: Any) -> str:
    """``signed`` (verified), ``badsig`` (signed flag set but the signature, its timestamp or
    the key failed) or ``unsigned`` -- for a message decoded by a signing parser."""
    if msg.get_signed():
        return "signed"
    header = getattr(msg, "_header", None)
    flags = getattr(header, "incompat_flags", 0)
    return "badsig" if flags & mavlink.MAVLINK_IFLAG_SIGNED else "unsigned"


def start_signing(link: Any, cfg: Any, log: Any) -> None:
    """Signing on ``link`` from the ``link`` config section (``cfg``), if it names a key
    file (docs/service.md "Security"; a key file others can read is refused). Unsigned
    frames are decoded and passed on: the service decides by source and kind."""
    if not cfg.signing_key_file:
        return
    key, form = open_signing_key(cfg.signing_key_file)
    link.setup_signing(key, accept_unsigned=True, state_file=cfg.signing_state_file)
    log.info(
        "signing on", key_file=cfg.signing_key_file, format=form,
        fingerprint=key_fingerprint(key), unsigned_telemetry=cfg.accept_unsigned_telemetry,
    )  # fmt: skip


def telemetry_trusted(msg: Any, accept_unsigned: bool, stats: Any, log: Any) -> bool:
    """With signing on: a vehicle message must be signed (an unsigned one only with
    ``accept_unsigned``, ``link.accept_unsigned_telemetry``); the rest never reach the
    telemetry, so the stale-data failsafe takes over. Counted in ``stats`` as
    ``refused_<unsigned|badsig>_telemetry``, logged at the first of each kind."""
    state = signature_state(msg)
    if state == "signed" or (state == "unsigned" and accept_unsigned):
        return True
    key = f"refused_{state}_telemetry"
    if not stats[key]:
        log.warning("vehicle message without a valid signature dropped", state=state)
    stats[key] += 1
    return False


def wall_timestamp() -> int:
    """Now as a MAVLink 2 signing timestamp (10 us since 2015-01-01; 0 for a clock before)."""
    return max(0, int((time.time() - SIGNING_EPOCH) * TS_PER_S))


def load_timestamp(path: str) -> int | None:
    """A persisted signing timestamp, or None (missing or unreadable file)."""
    try:
        with open(path, encoding="ascii") as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


class SigningClock:
    """Outgoing signing timestamps: ``start`` (the wall clock, or a persisted value when
    later) advanced by the *monotonic* clock, and at least +1 per message, so they track
    real time (as MAVProxy and ArduPilot do) and never go back within a run, whatever the
    wall clock does. All encoders of a link share one clock."""

    def __init__(self, start: int, now: Callable[[], float] = time.monotonic) -> None:
        self._start = start
        self._now = now
        self._t0 = now()
        self.last = start - 1

    def now(self) -> int:
        """The current timestamp, without using one up."""
        return max(self.last, self._start + int((self._now() - self._t0) * TS_PER_S))

    def next(self) -> int:
        """The timestamp for the next frame (strictly greater than the previous one)."""
        ts = max(self.last + 1, self._start + int((self._now() - self._t0) * TS_PER_S))
        self.last = ts
        return ts


class SigningParser(mavlink.MAVLink):
    """pymavlink's parser with the signature verified before the stream timestamp is kept."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        # pymavlink stores the frame's timestamp for its (link, sysid, compid) stream before
        # comparing signatures: a forged frame (wrong key) with a far-future timestamp
        # would then make every genuine frame of that stream look like a replay.
        key = self.signing.secret_key
        assert key is not None
        if hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False
        return bool(super().check_signature(msgbuf, srcSystem, srcComponent))
