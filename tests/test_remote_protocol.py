"""The wire protocol (orchestration/remote/protocol.py): addresses, fields, limits, HMAC.

Expected values come from the protocol's own definition (docs/remote.md, the module
docstring): the framing rules and field encodings, and RFC 2104's HMAC (Python's hmac is
the reference). The fuzz test (hypothesis) feeds random bytes to every field decoder:
anything but a value or a ProtocolError is a defect.
"""

from __future__ import annotations

import re
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchestration.remote import protocol as P
from orchestration.remote.protocol import ProtocolError, Reader, RemoteError, parse_address


# ----------------------------------------------------------------- addresses
@pytest.mark.parametrize("text, scheme, detail", [
    ("unix:/run/x.sock", "unix", "/run/x.sock"),
    ("unix:///run/x.sock", "unix", "/run/x.sock"),
    ("tcp://127.0.0.1:5000", "tcp", ("127.0.0.1", 5000)),
    ("tcp://[::1]:7", "tcp", ("::1", 7)),
    ("tcp://localhost:0", "tcp", ("localhost", 0)),
    ("fd:3", "fd", 3),
])
def test_addresses_parse(text, scheme, detail):
    a = parse_address(text)
    assert a.scheme == scheme
    got = {"unix": lambda: a.path, "tcp": lambda: (a.host, a.port), "fd": lambda: a.fd}[scheme]()
    assert got == detail
    assert parse_address(str(a)) == a  # str() is an address again


@pytest.mark.parametrize("text, says", [
    ("", "expected unix:PATH or tcp://HOST:PORT"),
    ("http://x:1", "expected unix:PATH"),
    ("unix:", "needs a path"),
    ("unix:/" + "x" * 200, "at most 107 bytes"),
    ("tcp://host", "expected tcp://HOST:PORT"),
    ("tcp://host:99999", "expected tcp://HOST:PORT"),
    ("tcp://host:1/path", "expected tcp://HOST:PORT"),
    ("fd:-1", "file descriptor"),
])
def test_bad_addresses_are_refused_with_the_rule(text, says):
    with pytest.raises(RemoteError, match=says):
        parse_address(text)


def test_loopback_is_told_apart():
    assert P.is_loopback("127.0.0.1") and P.is_loopback("::1") and P.is_loopback("localhost")
    assert not P.is_loopback("0.0.0.0") and not P.is_loopback("192.0.2.1")
    assert not P.is_loopback("no-such-host.invalid")


# ------------------------------------------------------------------ encoding
def test_fields_round_trip_exactly():
    # every field kind, with values at the edges (NaN's bits, -0.0, big counts)
    values = {"u8": 255, "bool": True, "u32": 2**32 - 1, "f64": -0.0, "str": "ä%s\x01",
              "vrs": [0, 2**32 - 1], "f64s": [float("nan"), 1e-308, -1.5],
              "i32s": [-(2**31), 2**31 - 1], "strs": ["", "x" * 1000], "bytes": b"\0\1\xff"}
    for kind, value in values.items():
        raw = P.pack_field(kind, value)
        r = Reader(raw)
        got = P.read_field(r, kind, kind)
        r.done()
        if kind == "f64s":
            assert struct.pack("<3d", *got) == struct.pack("<3d", *value)  # bit for bit
        elif kind == "f64":
            assert struct.pack("<d", got) == struct.pack("<d", value)
        elif kind == "str":
            assert got == value.encode()
        elif kind == "strs":
            assert got == [s.encode() for s in value]
        else:
            assert got == (tuple(value) if isinstance(value, list) else value)


@pytest.mark.parametrize("raw, says", [
    (b"\x01\x00\x00", "truncated frame"),                     # u32 length cut
    (b"\x00\x00\x00\x00", "at least its NUL"),                # string of length 0
    (b"\x02\x00\x00\x00ab", "ends with its only NUL"),        # no NUL
    (b"\x03\x00\x00\x00a\x00\x00", "ends with its only NUL"),  # an inner NUL
    (b"\x05\x00\x00\x00ab\x00", "truncated frame"),           # claims more than there is
])
def test_ill_formed_strings_are_refused(raw, says):
    with pytest.raises(ProtocolError, match=says):
        Reader(raw).string()


def test_array_counts_are_checked_before_anything_is_allocated():
    raw = P.U32.pack(2**31) + b"\0" * 8  # two billion Reals claimed, 8 bytes there
    with pytest.raises(ProtocolError, match="claims 2147483648 element"):
        Reader(raw).array("d", "values")


def test_booleans_are_zero_or_one():
    with pytest.raises(ProtocolError, match="a Boolean is 0 or 1, got 2"):
        Reader(b"\x02").boolean()


def test_frames_outside_the_limits_are_refused():
    with pytest.raises(ValueError):
        P.frame(b"")
    assert P.frame(b"x") == b"\x01\0\0\0x"


def test_the_c_header_is_the_protocol():
    # the C proxy's numbers come from protocol.py: every op, kind and limit is in it
    h = P.c_header()
    for op in P.OPS:
        assert f"#define OCP_OP_{op.name} 0x{op.code:02x}" in h
        assert f"case 0x{op.code:02x}: return {P.RESULT_KINDS[op.result]};" in h
    for name, code in P.KINDS.items():
        assert f"#define OCP_K_{name} 0x{code:02x}" in h
    assert f"#define OCP_MAX_FRAME {P.MAX_FRAME}u" in h
    assert len({op.code for op in P.OPS}) == len(P.OPS)  # no code used twice


def test_hmac_both_ways_differ_and_match_rfc2104():
    import hashlib
    import hmac

    secret, ns, nc = b"k" * 32, b"s" * 32, b"c" * 32
    assert P.client_mac(secret, ns, nc) == hmac.new(
        secret, b"odin-cosim client v1" + ns + nc, hashlib.sha256).digest()
    assert P.client_mac(secret, ns, nc) != P.server_mac(secret, ns, nc)  # no reflection


def test_secret_files_are_checked(tmp_path):
    f = tmp_path / "secret"
    f.write_bytes(b"0123456789abcdef\n")
    f.chmod(0o644)
    with pytest.raises(RemoteError, match="readable or writable by others"):
        P.read_secret(f)
    f.chmod(0o600)
    assert P.read_secret(f) == b"0123456789abcdef"  # the newline is not part of it
    f.write_bytes(b"short")
    with pytest.raises(RemoteError, match="has 5 bytes, at least 16"):
        P.read_secret(f)
    with pytest.raises(RemoteError, match="No such file"):
        P.read_secret(tmp_path / "none")


@given(st.binary(max_size=200))
@settings(max_examples=300, deadline=None)
def test_random_bytes_decode_or_raise_protocol_error(data):
    # every field kind over random bytes: a value, or a ProtocolError, nothing else
    for kind in P.FIELD_KINDS:
        try:
            P.read_field(Reader(data), kind, kind)
        except ProtocolError:
            pass


def test_docs_remote_md_lists_exactly_the_protocols_calls():
    # docs/remote.md is the readers' copy of the op table: it must be the protocol's
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "remote.md").read_text()
    rows = [line.split("|")[1:-1] for line in text.splitlines()
            if line.startswith("| 0x") and line.count("|") == 6]
    doc = [(int(c.strip(), 16), n.strip(), f.strip(), fi.strip(), r.strip())
           for c, n, f, fi, r in rows]
    want = [(op.code, op.name, op.function or "(none)", ", ".join(op.fields) or "-", op.result)
            for op in P.OPS]
    assert doc == want
    for name, code in P.KINDS.items():
        assert f"`0x{code:02x} {name}`" in text
