"""MAVLink 2 message signing on a :class:`~fcu.mavlink.links.Link`, after the MAVLink signing spec
(https://mavlink.io/en/guide/message_signing.html), built on pymavlink's codec support.

Once :func:`enable` has run on a link, the vehicle signs everything it sends on it and drops every
message that arrives unsigned (MAVLink 1 included), signed with another key, or replayed (a
timestamp not newer than the last one accepted on its stream). Nothing else changes:
``Link.receive()`` never returns a dropped message, because pymavlink (with ``robust_parsing``,
which every ``Link`` sets) turns a rejected message into a ``BAD_DATA`` message whose reason is
``"Invalid signature"``, and ``Link.receive()`` counts those in ``link.stats.bad``. (Without
``robust_parsing``, ``parse_buffer`` would raise ``MAVError("Invalid signature")`` instead.)

Wiring (``quadfcu serve --signing-key KEY``, as docs/mavlink.md names it)::

    key = signing.load_key(args.signing_key)             # in build(), before the server is made
    for link_id, (link, _) in enumerate(links):
        signing.enable(link, key, link_id)

No wrapper around ``receive``/``send`` is needed and the server needs no change. Counters, on
``link.codec.signing`` (a :class:`Signing`):

* ``goodsig_count``: signed messages accepted (pymavlink's);
* ``badsig_count``: signed messages refused, for any reason (pymavlink's);
* ``mismatch_count``: refused because the signature is wrong (another key, or corrupted);
* ``replay_count``: refused because the signature is right but the timestamp is not newer than
  the stream's last one, or a new stream starts more than a minute in the past;
* ``reject_count``: every message dropped for signing reasons, unsigned ones included
  (pymavlink's; each one is also in ``link.stats.bad``);
* ``unsigned_count``: unsigned messages let through by ``allow_unsigned`` (pymavlink's).

Two deliberate differences from pymavlink's own ``MAVLink.check_signature``:

* the signature is checked *before* the stream's timestamp is looked at or stored. pymavlink
  stores the timestamp of a message first, even when its signature then turns out to be wrong, so
  one forged packet with a far-future timestamp on a genuine stream (link id, system, component
  are in clear text) would make every later genuine message on that stream look replayed. The C
  library (``mavlink_signature_check``) checks the signature first, as done here;
* the outgoing timestamp (10 us units since 2015-01-01 00:00 UTC) follows the wall clock read
  when :func:`enable` ran, advanced by ``time.monotonic()``: it never goes backwards even if the
  system clock is stepped, it grows by at least one per message sent, and it jumps forward to the
  newest timestamp accepted from a peer, as the spec asks. pymavlink alone only counts up from
  whatever it was given.

A peer must therefore sign with a timestamp at most one minute behind the vehicle's clock when it
opens a stream (``mavutil``'s ``setup_signing`` and MAVProxy do; a bare codec whose
``signing.timestamp`` is left at 0 is refused as a stale stream).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import string
import time
import types
from collections.abc import Callable, Collection
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from sim.errors import ConfigError

from .links import Link

KEY_LEN = 32
#: UNIX time of the MAVLink signing epoch, 2015-01-01T00:00:00Z.
EPOCH_UNIX_S = 1420070400
#: Signing timestamp units per second (the timestamp counts 10 us steps).
TICKS_PER_S = 100_000
#: How far behind the local timestamp a new stream may start (the spec's one minute).
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
_TIMESTAMP_MASK = (1 << 48) - 1
_MAX_KEY_FILE = 4096
_HEX = frozenset(string.hexdigits)


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase, as MAVProxy's ``signing setup PASSPHRASE`` (and QGroundControl)
    make it: SHA-256 of the passphrase's bytes."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(text_or_path: str | os.PathLike[str]) -> bytes:
    """A 32-byte signing key from a command-line value.

    * a path to an existing file: the file holds one key in either form below (surrounding white
      space and the final newline are ignored);
    * 64 hex digits: the key itself;
    * anything else: a passphrase, hashed with SHA-256 as MAVProxy's ``signing setup`` does.

    Refused with a :class:`ConfigError` naming the problem: an empty value or file; a value that
    looks like a path (it holds a ``/``, a path separator, or starts with ``~``) but names no
    file (a passphrase of that shape goes into a key file); a file that cannot be read, is not
    text, is larger than 4 KiB or holds more than one line; a hex string of 32 or more digits that
    is not 64 long (a mistyped key would otherwise silently become a passphrase); and the all-zero
    key, which means "signing off" in SETUP_SIGNING.
    """
    if isinstance(text_or_path, os.PathLike):
        return _from_file(Path(text_or_path))
    if not isinstance(text_or_path, str):
        raise ConfigError(f"signing key: expected a passphrase, hex key or key file path, got {type(text_or_path)}")
    text = text_or_path
    if not text.strip():
        raise ConfigError("signing key: empty; give a passphrase, 64 hex digits or a key file")
    path = Path(text).expanduser()
    try:
        is_file = path.is_file()
    except (OSError, ValueError):  # a name too long to be a path, or with a NUL: not a file
        is_file = False
    if is_file:
        return _from_file(path)
    if "/" in text or os.sep in text or text.startswith("~"):
        raise ConfigError(f"signing key: no such key file {text!r} (a passphrase with a '/' goes into a key file)")
    return _from_text(text, "signing key")


def _from_file(path: Path) -> bytes:
    where = f"signing key file {str(path)!r}"
    try:
        if path.stat().st_size > _MAX_KEY_FILE:
            raise ConfigError(f"{where}: larger than {_MAX_KEY_FILE} bytes; it should hold one key")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read it: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not text; it should hold a passphrase or 64 hex digits") from None
    if "\x00" in text:
        raise ConfigError(f"{where}: not text; it should hold a passphrase or 64 hex digits")
    text = text.strip()
    if not text:
        raise ConfigError(f"{where}: empty")
    if "\n" in text or "\r" in text:
        raise ConfigError(f"{where}: more than one line; it should hold one passphrase or hex key")
    return _from_text(text, where)


def _from_text(text: str, where: str) -> bytes:
    digits = text[2:] if text[:2].lower() == "0x" else text
    if digits and all(c in _HEX for c in digits):
        if len(digits) == 2 * KEY_LEN:
            key = bytes.fromhex(digits)
        elif len(digits) >= KEY_LEN:
            raise ConfigError(f"{where}: {len(digits)} hex digits; a hex key has {2 * KEY_LEN}")
        else:
            key = passphrase_key(text)
    else:
        key = passphrase_key(text)
    if key == bytes(KEY_LEN):
        raise ConfigError(f"{where}: the all-zero key turns signing off; choose another")
    return key


def wall_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a UNIX time (now by default): 10 us units since 2015-01-01 UTC."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_UNIX_S) * TICKS_PER_S)) & _TIMESTAMP_MASK


class Signing(mavlink.MAVLinkSigning):
    """``codec.signing`` of a signed link: pymavlink's signing state with a clock and counters.

    ``timestamp`` reads as the larger of the last value stored (pymavlink adds one per message
    sent and raises it to accepted incoming timestamps) and the clock: the wall clock at creation
    plus the monotonic time since, in 10 us units. Successive reads never decrease, so every
    packet sent gets a strictly larger timestamp.
    """

    def __init__(
        self,
        key: bytes,
        link_id: int,
        allow_unsigned: Collection[int] = (),
        clock: Callable[[], float] | None = None,
    ) -> None:
        self._stored = 0
        if clock is None:
            wall0, mono0 = time.time(), time.monotonic()

            def clock() -> float:
                return wall0 + (time.monotonic() - mono0)

        self._clock = clock
        super().__init__()
        self.secret_key = bytes(key)
        self.link_id = int(link_id)
        self.sign_outgoing = True
        self.allow_unsigned = frozenset(int(i) for i in allow_unsigned)
        self.allow_unsigned_callback = self._allow
        self.mismatch_count = 0
        self.replay_count = 0

    @property
    def timestamp(self) -> int:  # type: ignore[override]
        return max(self._stored, wall_timestamp(self._clock()))

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._stored = int(value)

    def _allow(self, codec: mavlink.MAVLink, msg_id: int) -> bool:
        return msg_id in self.allow_unsigned


def check_signature(codec: mavlink.MAVLink, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """The signature check installed on a signed link's codec (replacing pymavlink's method):
    signature first, then the stream timestamp; state changes only for a message accepted."""
    sig = codec.signing
    digest = hashlib.sha256(sig.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        if isinstance(sig, Signing):
            sig.mismatch_count += 1
        return False
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(msgbuf[-12:-6], "little")
    stream = (link_id, src_system, src_component)
    last = sig.stream_timestamps.get(stream)
    if (timestamp <= last) if last is not None else (timestamp + NEW_STREAM_WINDOW < sig.timestamp):
        if isinstance(sig, Signing):
            sig.replay_count += 1
        return False
    sig.stream_timestamps[stream] = timestamp
    if timestamp > sig.timestamp:
        sig.timestamp = timestamp
    return True


def enable(
    link: Link,
    key: bytes,
    link_id: int,
    allow_unsigned: Collection[int] = (),
) -> Signing:
    """Sign everything ``link`` sends and drop what arrives unsigned, wrongly signed or replayed.

    ``key``: 32 bytes (from :func:`load_key`). ``link_id``: 0-255, one per link of the vehicle
    (the spec's channel number). ``allow_unsigned``: message ids still accepted unsigned
    (default none; the spec's example is RADIO_STATUS from a local radio). Replaces
    ``link.codec.signing`` with a fresh :class:`Signing` (its stream table starts empty) and
    installs :func:`check_signature` on the codec. Returns the new signing state.
    """
    key = bytes(key)
    if len(key) != KEY_LEN:
        raise ConfigError(f"signing key: {len(key)} bytes; a key has {KEY_LEN}")
    if key == bytes(KEY_LEN):
        raise ConfigError("signing key: the all-zero key turns signing off; choose another")
    if not 0 <= int(link_id) <= 255:
        raise ConfigError(f"signing link id {link_id}: must be within 0-255")
    codec = link.codec
    codec.signing = Signing(key, int(link_id), allow_unsigned)
    codec.check_signature = types.MethodType(check_signature, codec)
    return codec.signing


def disable(link: Link) -> None:
    """Back to unsigned: send unsigned, accept everything (signed messages unchecked)."""
    codec = link.codec
    codec.signing = mavlink.MAVLinkSigning()
    codec.__dict__.pop("check_signature", None)


def is_enabled(link: Link) -> bool:
    return link.codec.signing.secret_key is not None
