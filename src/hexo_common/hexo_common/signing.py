"""Authentication of every message that can move a joint (MAVLink 2 message signing, adapted).

No rclpy here: this module signs and checks *bytes*; hexo_common/ros_signing.py applies it to ROS
messages (payload = a deterministic canonical encoding of the message without its ``signature``
field; not the CDR bytes, whose alignment padding Fast CDR leaves uninitialised).

Scheme (hexo_msgs/Signature):

    mac = HMAC-SHA256(key, b"HEXO-SIG-1" | type_name (UTF-8) | b"\\0" | link_id (1 byte)
                           | timestamp_us (8 bytes, little endian) | payload)[:16]

* ``key``: the deployment's secret, 32 random bytes, kept in a key file (64 hex characters and a
  newline, mode 0600, created by ``hexo-keygen``). Every signer and every receiver of the
  deployment loads the same file (:func:`load_key`).
* ``type_name``: the ROS type ("hexo_msgs/msg/JointReference"), so a valid signature on one type
  never validates a message of another type with the same bytes.
* ``link_id``: the sender's role (``LINK_*`` below); the receiver keeps the last accepted
  timestamp per link_id.
* ``timestamp_us``: microseconds since the Unix epoch (signer's wall clock), strictly increasing
  per :class:`Signer` even if the wall clock steps back.

A receiver (:class:`Verifier`) rejects, in this order: no mac ("unsigned"); a mac of the wrong
length or a mac that differs ("forged"); a timestamp not strictly greater than the last one it
accepted from that link_id ("replayed"); a timestamp older than ``max_age`` seconds
("stale_signature") or further than ``future_tolerance`` seconds ahead of its clock
("future_signature"). Only an accepted message advances the per-link timestamp, so a forged
message can never make a later genuine one look replayed.

Limits (stated, not hidden): signers and verifiers need clocks synchronised to well within
``max_age``/``future_tolerance`` (same machine, or NTP/PTP); the key is symmetric, so anything that
can read the key file can sign; a message recorded and re-sent within the window is rejected only
because its timestamp is not newer than the one already accepted (the receiver must have seen the
original, which holds for a live topic).
"""
from __future__ import annotations

import collections
import hashlib
import hmac
import os
import secrets
import stat
import threading
import time

__all__ = [
    "SigningKeyError",
    "default_key_path",
    "create_key_file",
    "load_key",
    "compute_mac",
    "Signer",
    "Verifier",
    "REJECT_REASONS",
    "MAC_LEN",
    "KEY_LEN",
    "DOMAIN_TAG",
    "LINK_GENERATOR",
    "LINK_ADAPTER",
    "LINK_OPERATOR",
    "LINK_TOOL",
]

#: Sender roles (hexo_msgs/Signature.link_id).
LINK_GENERATOR = 1  # ProMP generator node -> /hexo/reference
LINK_ADAPTER = 2  # PI^BB adapter node -> /hexo/promp_weights
LINK_OPERATOR = 3  # operator console (hexo-operator) -> operator_reset service
LINK_TOOL = 4  # offline tools / tests that publish commands deliberately

#: Length of the truncated HMAC-SHA256 (bytes).
MAC_LEN = 16
#: Length of the secret key (bytes); the key file holds it as 2 * KEY_LEN hex characters.
KEY_LEN = 32
#: Domain separation tag (version of this scheme) at the start of every signed byte string.
DOMAIN_TAG = b"HEXO-SIG-1"
#: Every reason :meth:`Verifier.check` may return.
REJECT_REASONS = ("unsigned", "forged", "replayed", "stale_signature", "future_signature")

_UINT64_MAX = (1 << 64) - 1


class SigningKeyError(ValueError):
    """The key file is absent, unreadable, too widely readable or malformed (message says which and how to fix it)."""


def default_key_path() -> str:
    """Key file path: ``$HEXO_KEY_FILE`` if set and non-empty, else ``~/.config/hexo/command.key``."""
    env = os.environ.get("HEXO_KEY_FILE", "")
    if env:
        return os.path.expanduser(env)
    return os.path.join(os.path.expanduser("~"), ".config", "hexo", "command.key")


def create_key_file(path: str) -> None:
    """Create a new key file at ``path``: 32 bytes from :func:`secrets.token_bytes` as 64 hex chars + newline.

    The file is created with ``O_CREAT | O_EXCL`` and mode 0600, so it never exists with wider
    permissions and an existing key is never overwritten (deleting a key is a deliberate act: every
    node of the deployment must then get the new one). A missing parent directory is created with
    mode 0700. Raises :class:`SigningKeyError` if the file exists or cannot be written.
    """
    path = os.fspath(path)
    if not path:
        raise SigningKeyError("empty key file path")
    parent = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(parent, mode=0o700, exist_ok=True)
    except OSError as e:
        raise SigningKeyError(f"cannot create the key directory {parent}: {e.strerror or e}") from e
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError as e:
        raise SigningKeyError(
            f"a key already exists at {path}: refusing to overwrite it (every node of the deployment uses "
            f"it; delete it yourself first if you really want a new key)") from e
    except OSError as e:
        raise SigningKeyError(f"cannot create the key file {path}: {e.strerror or e}") from e
    try:
        data = (secrets.token_bytes(KEY_LEN).hex() + "\n").encode("ascii")
        written = 0
        while written < len(data):
            written += os.write(fd, data[written:])
        os.fsync(fd)
    except OSError as e:
        os.close(fd)
        try:
            os.unlink(path)
        except OSError:
            pass
        raise SigningKeyError(f"cannot write the key file {path}: {e.strerror or e}") from e
    os.close(fd)


def load_key(path: str | None = None) -> bytes:
    """Read the 32-byte key from ``path`` (``None`` or "" = :func:`default_key_path`).

    Refuses (:class:`SigningKeyError`, message naming the problem and the fix): a missing file; a
    path that is not a regular file; a file readable or writable by group or others
    (``st_mode & 0o077``); content that is not exactly 64 hex characters (surrounding whitespace
    allowed). The mode is checked on the opened descriptor (no race between check and read).
    """
    if path is None or path == "":
        path = default_key_path()
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError as e:
        raise SigningKeyError(
            f"no command key at {path}: create one with `hexo-keygen {path}` and give the same file to every "
            f"node of the deployment (parameter key_file, or $HEXO_KEY_FILE)") from e
    except OSError as e:
        raise SigningKeyError(f"cannot open the command key {path}: {e.strerror or e}") from e
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"command key {path} is not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise SigningKeyError(
                f"command key {path} has mode {mode:04o}: it is accessible by group/others, anyone who can read "
                f"it can move the joints; refusing it. Fix: chmod 600 {path}")
        raw = os.read(fd, 4096)
    except OSError as e:
        raise SigningKeyError(f"cannot read the command key {path}: {e.strerror or e}") from e
    finally:
        os.close(fd)
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        text = None
    if text is None or len(text) != 2 * KEY_LEN:
        raise SigningKeyError(
            f"command key {path} is malformed: expected {2 * KEY_LEN} hex characters (a file made by hexo-keygen)")
    try:
        key = bytes.fromhex(text)
    except ValueError as e:
        raise SigningKeyError(
            f"command key {path} is malformed: not hexadecimal (expected a file made by hexo-keygen)") from e
    return key


def _check_key(key) -> bytes:
    if not isinstance(key, (bytes, bytearray)) or len(key) < 16:
        raise SigningKeyError("signing key must be bytes of length >= 16 (use load_key())")
    return bytes(key)


def compute_mac(key: bytes, type_name: str, link_id: int, timestamp_us: int, payload: bytes) -> bytes:
    """The 16-byte mac of the scheme above (raises ValueError/TypeError on out-of-range fields)."""
    if not (0 <= link_id <= 255):
        raise ValueError(f"link_id {link_id} outside 0..255")
    if not (0 <= timestamp_us <= _UINT64_MAX):
        raise ValueError(f"timestamp {timestamp_us} outside uint64")
    h = hmac.new(key, DOMAIN_TAG, hashlib.sha256)
    h.update(type_name.encode("utf-8"))
    h.update(b"\0")
    h.update(bytes((link_id,)))
    h.update(timestamp_us.to_bytes(8, "little"))
    h.update(payload)
    return h.digest()[:MAC_LEN]


class Signer:
    """Signs payloads for one sender role ``link_id`` (0..255) with ``key``.

    ``sign`` returns ``(link_id, timestamp_us, mac)`` with ``timestamp_us = max(last + 1,
    int(clock() * 1e6))``: strictly increasing across calls of this signer even when the wall clock
    steps back. Thread-safe.
    """

    def __init__(self, key: bytes, link_id: int, clock=time.time):
        self._key = _check_key(key)
        if isinstance(link_id, bool) or not isinstance(link_id, int) or not (0 <= link_id <= 255):
            raise ValueError(f"link_id must be an int in 0..255, got {link_id!r}")
        self.link_id = link_id
        self._clock = clock
        self._last = -1
        self._lock = threading.Lock()

    @property
    def last_timestamp(self) -> int:
        """Timestamp (µs) of the last signature made, -1 before the first."""
        return self._last

    def sign(self, type_name: str, payload: bytes) -> tuple[int, int, bytes]:
        if not isinstance(type_name, str):
            raise TypeError("type_name must be a str")
        if not isinstance(payload, _BYTES_LIKE):
            raise TypeError("payload must be bytes")
        with self._lock:
            ts = max(self._last + 1, int(self._clock() * 1e6))
            if ts > _UINT64_MAX:
                raise ValueError("signer timestamp overflowed uint64")
            self._last = ts
        return self.link_id, ts, compute_mac(self._key, type_name, self.link_id, ts, payload)


_BYTES_LIKE = (bytes, bytearray, memoryview)


def _as_int(v):
    if isinstance(v, bool):
        return None
    try:
        return int(v.__index__())
    except Exception:
        return None


class Verifier:
    """Checks signatures made with ``key`` (see the module doc for the rules and their order).

    ``check(type_name, link_id, timestamp_us, mac, payload)`` returns ``None`` when the message is
    accepted, else a reason from :data:`REJECT_REASONS`. It never raises on any field value (a
    field of the wrong type or range is "forged"). ``rejected`` counts per reason, ``accepted``
    counts accepted messages. The per-link table is bounded (link_id is a uint8: <= 256 entries).
    ``max_age``/``future_tolerance`` are in seconds against ``clock()`` (seconds since the epoch).
    Thread-safe.
    """

    def __init__(self, key: bytes, max_age: float = 1.0, future_tolerance: float = 0.5, clock=time.time):
        self._key = _check_key(key)
        if not (max_age > 0) or not (future_tolerance >= 0):
            raise ValueError("max_age must be > 0 and future_tolerance >= 0 (seconds)")
        self.max_age = float(max_age)
        self.future_tolerance = float(future_tolerance)
        self._clock = clock
        self._last: dict[int, int] = {}
        self._lock = threading.Lock()
        self.rejected: collections.Counter = collections.Counter()
        self.accepted = 0

    def last_accepted(self, link_id: int):
        """Last accepted timestamp (µs) for ``link_id``, or None."""
        return self._last.get(link_id)

    def reject(self, reason: str) -> str:
        """Count a rejection decided outside ``check`` (e.g. an undecodable message); returns ``reason``."""
        with self._lock:
            self.rejected[reason] += 1
        return reason

    def check(self, type_name, link_id, timestamp_us, mac, payload):
        try:
            # An int would be bytes(n) zeros (or a MemoryError): not a mac.
            mac_b = b"" if mac is None else None if isinstance(mac, int) else bytes(mac)
        except Exception:
            mac_b = None
        if mac_b is None:
            return self.reject("forged")
        if len(mac_b) == 0:
            return self.reject("unsigned")
        lid = _as_int(link_id)
        ts = _as_int(timestamp_us)
        if (len(mac_b) != MAC_LEN or lid is None or ts is None or not isinstance(type_name, str)
                or not isinstance(payload, _BYTES_LIKE) or not (0 <= lid <= 255) or not (0 <= ts <= _UINT64_MAX)):
            return self.reject("forged")
        try:
            expected = compute_mac(self._key, type_name, lid, ts, payload)
        except Exception:
            return self.reject("forged")
        if not hmac.compare_digest(expected, mac_b):
            return self.reject("forged")
        with self._lock:
            last = self._last.get(lid)
            if last is not None and ts <= last:
                self.rejected["replayed"] += 1
                return "replayed"
            now_us = self._clock() * 1e6
            if ts < now_us - self.max_age * 1e6:
                self.rejected["stale_signature"] += 1
                return "stale_signature"
            if ts > now_us + self.future_tolerance * 1e6:
                self.rejected["future_signature"] += 1
                return "future_signature"
            self._last[lid] = ts
            self.accepted += 1
        return None
