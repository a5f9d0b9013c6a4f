"""Command signing (hexo_common/signing.py) against independent reference values.

The expected mac is computed here with hmac/hashlib on a byte string built by hand from the
documented layout, never with the module's own helper. Every rejection reason is produced, a
forged message cannot poison the replay window, timestamps stay strictly increasing under a
backward wall clock, and key files are refused unless they are private and well formed.
Hypothesis: arbitrary payloads, timestamps and macs never raise and only the exact signed bytes
verify.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import stat

import pytest
from hypothesis import given, settings, strategies as st

from hexo_common import signing
from hexo_common.signing import (
    LINK_ADAPTER, LINK_GENERATOR, LINK_OPERATOR, LINK_TOOL, REJECT_REASONS, Signer, SigningKeyError, Verifier,
    create_key_file, default_key_path, load_key,
)

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
T_NOW = 1_800_000_000.25  # s since the epoch
TYPE = "hexo_msgs/msg/JointReference"


class FakeClock:
    def __init__(self, t=T_NOW):
        self.t = t

    def __call__(self):
        return self.t


def reference_mac(key, type_name, link_id, ts, payload):
    data = b"HEXO-SIG-1" + type_name.encode() + b"\x00" + bytes([link_id]) + ts.to_bytes(8, "little") + payload
    return hmac.new(key, data, hashlib.sha256).digest()[:16]


def test_link_ids_are_distinct_uint8():
    ids = [LINK_GENERATOR, LINK_ADAPTER, LINK_OPERATOR, LINK_TOOL]
    assert ids == [1, 2, 3, 4]
    assert set(REJECT_REASONS) == {"unsigned", "forged", "replayed", "stale_signature", "future_signature"}


def test_mac_matches_an_independent_hmac_and_a_fixed_vector():
    clock = FakeClock()
    s = Signer(KEY, LINK_GENERATOR, clock=clock)
    link, ts, mac = s.sign(TYPE, b"\x01\x02payload")
    assert link == LINK_GENERATOR
    assert ts == 1_800_000_000_250_000
    assert mac == reference_mac(KEY, TYPE, 1, ts, b"\x01\x02payload")
    assert len(mac) == 16
    # A fixed vector (hand-built input; guards the layout against silent change).
    data = b"HEXO-SIG-1" + b"a/msg/B" + b"\0" + b"\x07" + (5).to_bytes(8, "little") + b"xyz"
    assert signing.compute_mac(KEY, "a/msg/B", 7, 5, b"xyz") == hmac.new(KEY, data, "sha256").digest()[:16]


def test_accepts_a_valid_signature_and_counts():
    clock = FakeClock()
    s, v = Signer(KEY, LINK_GENERATOR, clock=clock), Verifier(KEY, clock=clock)
    for i in range(3):
        clock.t += 0.002
        assert v.check(TYPE, *s.sign(TYPE, b"p%d" % i), b"p%d" % i) is None
    assert v.accepted == 3 and sum(v.rejected.values()) == 0
    assert v.last_accepted(LINK_GENERATOR) == s.last_timestamp


def test_every_rejection_reason():
    clock = FakeClock()
    s, v = Signer(KEY, LINK_GENERATOR, clock=clock), Verifier(KEY, max_age=1.0, future_tolerance=0.5, clock=clock)
    payload = b"cmd"
    link, ts, mac = s.sign(TYPE, payload)
    assert v.check(TYPE, link, ts, b"", payload) == "unsigned"
    assert v.check(TYPE, link, ts, [], payload) == "unsigned"
    assert v.check(TYPE, link, ts, mac[:15], payload) == "forged"          # wrong length
    assert v.check(TYPE, link, ts, mac + b"\0", payload) == "forged"
    assert v.check(TYPE, link, ts, bytes(16), payload) == "forged"         # right length, wrong value
    assert v.check(TYPE, link, ts, mac, payload + b"!") == "forged"        # payload changed
    assert v.check("hexo_msgs/msg/ProMPWeights", link, ts, mac, payload) == "forged"  # type changed
    assert v.check(TYPE, LINK_ADAPTER, ts, mac, payload) == "forged"       # link id changed
    assert v.check(TYPE, link, ts + 1, mac, payload) == "forged"           # timestamp changed
    other = Signer(OTHER_KEY, LINK_GENERATOR, clock=clock).sign(TYPE, payload)
    assert v.check(TYPE, *other, payload) == "forged"                      # wrong key
    assert v.check(TYPE, link, ts, mac, payload) is None
    assert v.check(TYPE, link, ts, mac, payload) == "replayed"             # same message again
    # Stale: signed 1.5 s ago (by a signer whose clock was then), first seen now.
    old = Signer(KEY, LINK_ADAPTER, clock=FakeClock(T_NOW - 1.5)).sign(TYPE, payload)
    assert v.check(TYPE, *old, payload) == "stale_signature"
    future = Signer(KEY, LINK_OPERATOR, clock=FakeClock(T_NOW + 0.6)).sign(TYPE, payload)
    assert v.check(TYPE, *future, payload) == "future_signature"
    # Within the windows: 0.9 s old and 0.4 s ahead are accepted.
    assert v.check(TYPE, *Signer(KEY, LINK_TOOL, clock=FakeClock(T_NOW - 0.9)).sign(TYPE, payload), payload) is None
    assert v.check(TYPE, *Signer(KEY, 9, clock=FakeClock(T_NOW + 0.4)).sign(TYPE, payload), payload) is None
    assert dict(v.rejected) == {"unsigned": 2, "forged": 8, "replayed": 1, "stale_signature": 1,
                                "future_signature": 1}
    assert v.accepted == 3


def test_replay_of_an_older_message_is_rejected_even_within_the_age_window():
    clock = FakeClock()
    s, v = Signer(KEY, LINK_GENERATOR, clock=clock), Verifier(KEY, clock=clock)
    first = s.sign(TYPE, b"a")
    clock.t += 0.01
    second = s.sign(TYPE, b"b")
    assert v.check(TYPE, *second, b"b") is None
    assert v.check(TYPE, *first, b"a") == "replayed"   # older than the last accepted, though fresh
    # Another link has its own window.
    assert v.check(TYPE, *Signer(KEY, LINK_TOOL, clock=FakeClock(T_NOW)).sign(TYPE, b"c"), b"c") is None


def test_a_forged_message_does_not_poison_the_replay_window():
    clock = FakeClock()
    s, v = Signer(KEY, LINK_GENERATOR, clock=clock), Verifier(KEY, clock=clock)
    link, ts, mac = s.sign(TYPE, b"genuine")
    # An attacker without the key sends a far newer timestamp on the same link first.
    assert v.check(TYPE, link, ts + 400_000, bytes(16), b"evil") == "forged"
    assert v.check(TYPE, link, ts + 400_000, b"\xff" * 16, b"genuine") == "forged"
    assert v.last_accepted(link) is None
    assert v.check(TYPE, link, ts, mac, b"genuine") is None


def test_signer_timestamps_strictly_increase_under_a_backward_clock():
    clock = FakeClock()
    s = Signer(KEY, LINK_GENERATOR, clock=clock)
    stamps = [s.sign(TYPE, b"x")[1]]
    for dt in (0.001, -5.0, 0.0, 0.0, -0.0001, 2.0, -1.0):
        clock.t += dt
        stamps.append(s.sign(TYPE, b"x")[1])
    assert stamps[:2] == [1_800_000_000_250_000, 1_800_000_000_251_000]
    # The clock is behind the last stamp from the -5 s step on: +1 us each time.
    assert stamps[2:] == [1_800_000_000_251_000 + k for k in range(1, 7)]
    clock.t += 10.0                                            # wall clock ahead again: follows it
    assert s.sign(TYPE, b"x")[1] == int(clock.t * 1e6) > stamps[-1]
    # Every signature from this signer is accepted in order by a verifier at the signer's clock.
    v = Verifier(KEY, max_age=10.0, future_tolerance=10.0, clock=clock)
    clock.t = T_NOW
    s2 = Signer(KEY, LINK_ADAPTER, clock=clock)
    for dt in (0.0, 0.0, -0.5, 0.0):
        clock.t += dt
        assert v.check(TYPE, *s2.sign(TYPE, b"q"), b"q") is None


def test_constructor_validation():
    with pytest.raises(ValueError):
        Signer(KEY, 256)
    with pytest.raises(ValueError):
        Signer(KEY, -1)
    with pytest.raises(SigningKeyError):
        Signer(b"short", 1)
    with pytest.raises(SigningKeyError):
        Verifier("not bytes" * 10)
    with pytest.raises(ValueError):
        Verifier(KEY, max_age=0)


def test_malformed_fields_are_forged_never_raise():
    clock = FakeClock()
    v = Verifier(KEY, clock=clock)
    link, ts, mac = Signer(KEY, 1, clock=clock).sign(TYPE, b"p")
    for args in [(TYPE, 300, ts, mac, b"p"), (TYPE, -1, ts, mac, b"p"), (TYPE, "1", ts, mac, b"p"),
                 (TYPE, 1, 2**64, mac, b"p"), (TYPE, 1, -5, mac, b"p"), (TYPE, 1, 1.5, mac, b"p"),
                 (None, 1, ts, mac, b"p"), (TYPE, 1, ts, mac, None), (TYPE, 1, ts, object(), b"p"),
                 (TYPE, 1, ts, [999] * 16, b"p"), (TYPE, True, ts, mac, b"p")]:
        assert v.check(*args) == "forged", args
    assert v.check(TYPE, 1, ts, None, b"p") == "unsigned"
    assert v.accepted == 0


def test_the_per_link_table_is_bounded():
    clock = FakeClock()
    v = Verifier(KEY, clock=clock)
    for link in range(256):
        assert v.check(TYPE, *Signer(KEY, link, clock=clock).sign(TYPE, b""), b"") is None
    assert len(v._last) == 256


# ---- key files ------------------------------------------------------------------------------

def test_create_and_load_key_file(tmp_path):
    path = tmp_path / "sub" / "command.key"
    create_key_file(str(path))
    st_ = os.stat(path)
    assert stat.S_IMODE(st_.st_mode) == 0o600
    assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    text = path.read_text()
    assert len(text) == 65 and text.endswith("\n") and bytes.fromhex(text.strip())
    key = load_key(str(path))
    assert key == bytes.fromhex(text.strip()) and len(key) == 32
    # A second key is different (random), and the first is never overwritten.
    with pytest.raises(SigningKeyError, match="already exists.*refusing to overwrite"):
        create_key_file(str(path))
    assert path.read_text() == text
    other = tmp_path / "other.key"
    create_key_file(str(other))
    assert load_key(str(other)) != key


def test_key_file_created_private_even_with_a_permissive_umask(tmp_path):
    old = os.umask(0)
    try:
        create_key_file(str(tmp_path / "k"))
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "k").st_mode) == 0o600


def test_group_or_world_readable_key_is_refused(tmp_path):
    path = tmp_path / "k"
    create_key_file(str(path))
    os.chmod(path, 0o644)
    with pytest.raises(SigningKeyError) as info:
        load_key(str(path))
    assert "0644" in str(info.value) and f"chmod 600 {path}" in str(info.value)
    os.chmod(path, 0o640)
    with pytest.raises(SigningKeyError, match="0640"):
        load_key(str(path))
    os.chmod(path, 0o600)
    assert len(load_key(str(path))) == 32
    os.chmod(path, 0o400)
    assert len(load_key(str(path))) == 32


def test_missing_key_message_names_the_path_and_hexo_keygen(tmp_path):
    path = tmp_path / "nope.key"
    with pytest.raises(SigningKeyError) as info:
        load_key(str(path))
    msg = str(info.value)
    assert f"no command key at {path}" in msg and f"hexo-keygen {path}" in msg


@pytest.mark.parametrize("content", ["", "abc\n", "zz" * 32 + "\n", "00" * 31 + "\n", "00" * 33 + "\n",
                                     "\xe9" * 64])
def test_malformed_key_content_is_refused(tmp_path, content):
    path = tmp_path / "k"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, content.encode("latin-1"))
    os.close(fd)
    with pytest.raises(SigningKeyError, match="malformed"):
        load_key(str(path))


def test_a_directory_is_not_a_key(tmp_path):
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(SigningKeyError):
        load_key(str(d))


def test_default_key_path(monkeypatch, tmp_path):
    monkeypatch.setenv("HEXO_KEY_FILE", str(tmp_path / "x.key"))
    assert default_key_path() == str(tmp_path / "x.key")
    monkeypatch.setenv("HEXO_KEY_FILE", "")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_key_path() == str(tmp_path / ".config" / "hexo" / "command.key")
    monkeypatch.delenv("HEXO_KEY_FILE")
    assert default_key_path() == str(tmp_path / ".config" / "hexo" / "command.key")
    create_key_file(default_key_path())
    assert load_key() == load_key(None) == load_key("")


# ---- properties -----------------------------------------------------------------------------

@settings(max_examples=300, deadline=None, derandomize=True)
@given(payload=st.binary(max_size=300), link=st.integers(0, 255),
       dt=st.floats(-0.99, 0.49, allow_nan=False),
       tamper=st.one_of(st.none(), st.binary(max_size=300)),
       mac_junk=st.one_of(st.none(), st.binary(max_size=40)))
def test_only_the_exact_signed_bytes_verify(payload, link, dt, tamper, mac_junk):
    clock = FakeClock()
    v = Verifier(KEY, clock=clock)
    lid, ts, mac = Signer(KEY, link, clock=FakeClock(T_NOW + dt)).sign(TYPE, payload)
    assert mac == reference_mac(KEY, TYPE, link, ts, payload)
    if mac_junk is not None and mac_junk != mac:
        assert v.check(TYPE, lid, ts, mac_junk, payload) in ("unsigned", "forged")
    if tamper is not None and tamper != payload:
        assert v.check(TYPE, lid, ts, mac, tamper) == "forged"
    assert v.check(TYPE, lid, ts, mac, payload) is None
    assert v.check(TYPE, lid, ts, mac, payload) == "replayed"


@settings(max_examples=300, deadline=None, derandomize=True)
@given(link=st.one_of(st.integers(-2**70, 2**70), st.floats(), st.text(max_size=3), st.none()),
       ts=st.one_of(st.integers(-2**70, 2**70), st.floats(), st.none()),
       mac=st.one_of(st.binary(max_size=40), st.lists(st.integers(-300, 300), max_size=20), st.none()),
       payload=st.one_of(st.binary(max_size=50), st.none(), st.integers()),
       type_name=st.one_of(st.text(max_size=30), st.none()))
def test_arbitrary_fields_never_raise_and_never_verify(link, ts, mac, payload, type_name):
    clock = FakeClock()
    v = Verifier(KEY, clock=clock)
    r = v.check(type_name, link, ts, mac, payload)
    assert r in ("unsigned", "forged")   # no valid mac without the key (2^-128)
    assert v.accepted == 0 and sum(v.rejected.values()) == 1
