"""The sync/trigger box line protocol, version 1 (spec: docs/sync-box-protocol.md): parse and format.

One message per ASCII line::

    $<seq>,<VERB>[,<key>=<value>]...*<CRC>\r\n        e.g.  $17,PULSE,n=1200,t=10000433*88

`seq` is the sender's own counter (0..65535, +1 per line, wraps), `CRC` is CRC-8 (polynomial 0x07, init 0,
the ATM/SMBus variant) over the bytes between `$` and `*`, as two upper-case hex digits. Parsing is strict:
anything off the grammar, a bad checksum, an unknown verb or a missing/ill-typed required field raises
`ProtocolError`. Extra fields are kept (a newer box may add some); the verb set is closed per major version.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Mapping

from capture.errors import ProtocolError

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 160
SEQ_MODULO = 65536

# Host -> box commands, and box -> host replies/events, with their required fields and types.
COMMANDS: dict[str, dict[str, type]] = {
    "HELLO": {"proto": int},
    "PING": {},
    "ARM": {},          # optional: rate=<Hz float>, report=<every Nth pulse>
    "START": {},
    "STOP": {},
    "STATUS": {},
    "DISARM": {},       # ARMED (or IDLE) -> IDLE; added within v1, a box without it answers ERROR,code=BAD_LINE
}
BOX_MESSAGES: dict[str, dict[str, type]] = {
    "ACK": {"re": int, "cmd": str},
    "NAK": {"re": int, "cmd": str, "code": str},
    "PULSE": {"n": int, "t": int},      # pulse count since START (1 = first), device time in microseconds
    "ERROR": {"code": str},             # asynchronous fault on the box (OVERRUN, BAD_CHECKSUM, ...)
    "BOOT": {"fw": str, "t": int},      # the box (re)started: its clock and counters were reset
}
VERBS: dict[str, dict[str, type]] = {**COMMANDS, **BOX_MESSAGES}
# Fields an ACK to each command must carry because the host uses them (their types: TYPED_OPTIONAL).
ACK_FIELDS: dict[str, tuple[str, ...]] = {
    "HELLO": ("proto",), "PING": ("t",), "STATUS": ("state", "n"), "ARM": (), "START": ("t",), "STOP": ("n",),
    "DISARM": (),
}
# Fields of known meaning that must have a type when present (beyond the required ones).
TYPED_OPTIONAL: dict[str, type] = {"t": int, "n": int, "rate": float, "report": int, "proto": int, "re": int}

_VERB_RE = re.compile(r"[A-Z][A-Z_]{0,15}\Z")
_KEY_RE = re.compile(r"[a-z][a-z0-9_]{0,15}\Z")
_VALUE_RE = re.compile(r"[A-Za-z0-9._+\-:/]{0,32}\Z")
_SEQ_RE = re.compile(r"[0-9]{1,5}\Z")
_INT_RE = re.compile(r"-?[0-9]{1,20}\Z")


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8/SMBus (poly 0x07, init 0x00, no reflection, no final xor); crc8(b'123456789') == 0xF4."""
    crc = 0
    for b in data:
        crc = _CRC8[crc ^ b]
    return crc


@dataclass(frozen=True)
class Message:
    """One protocol line. `fields` keeps the values as the strings sent; read them with `get_int`/`get_float`/`get`."""

    seq: int
    verb: str
    fields: Mapping[str, str] = field(default_factory=dict)

    def get_int(self, key: str) -> int:
        return int(self.fields[key])

    def get_float(self, key: str) -> float:
        return float(self.fields[key])

    def get(self, key: str, default: str | None = None) -> str | None:
        return self.fields.get(key, default)


def _check_value(verb: str, key: str, value: str, kind: type, line: str) -> None:
    try:
        if kind is int:
            if not _INT_RE.match(value):
                raise ValueError
        elif kind is float:
            float(value)
        elif not value:
            raise ValueError
    except ValueError:
        raise ProtocolError(f"{verb} field {key}={value!r} is not a valid {kind.__name__} in line {line!r}") from None


def make_message(seq: int, verb: str, **fields: object) -> Message:
    """Build and validate a message; values are formatted with str() (floats with repr precision)."""
    text = {k: (repr(v) if isinstance(v, float) else str(v)) for k, v in fields.items()}
    msg = Message(seq % SEQ_MODULO, verb, text)
    validate(msg)
    return msg


def validate(msg: Message, line: str = "") -> None:
    """Raise `ProtocolError` unless `msg` obeys the grammar and the verb's required fields."""
    where = line or f"{msg.verb} message"
    if not (0 <= msg.seq < SEQ_MODULO):
        raise ProtocolError(f"sequence number {msg.seq} out of range 0..{SEQ_MODULO - 1} in {where!r}")
    if not _VERB_RE.match(msg.verb):
        raise ProtocolError(f"malformed verb {msg.verb!r} in {where!r}")
    spec = VERBS.get(msg.verb)
    if spec is None:
        raise ProtocolError(f"unknown verb {msg.verb!r} in {where!r} (protocol v{PROTOCOL_VERSION})")
    for key, value in msg.fields.items():
        if not _KEY_RE.match(key):
            raise ProtocolError(f"malformed field name {key!r} in {where!r}")
        if not _VALUE_RE.match(value):
            raise ProtocolError(f"malformed value {key}={value!r} in {where!r}")
    for key, kind in spec.items():
        if key not in msg.fields:
            raise ProtocolError(f"{msg.verb} lacks required field {key!r} in {where!r}")
    for key, value in msg.fields.items():
        kind = spec.get(key) or TYPED_OPTIONAL.get(key)
        if kind is not None:
            _check_value(msg.verb, key, value, kind, where)


def format_line(msg: Message) -> bytes:
    """The wire form of `msg`, CRLF-terminated. Raises `ProtocolError` if it is not a valid message."""
    validate(msg)
    body = ",".join([str(msg.seq), msg.verb, *(f"{k}={v}" for k, v in msg.fields.items())]).encode("ascii")
    line = b"$" + body + b"*" + f"{crc8(body):02X}".encode("ascii") + b"\r\n"
    if len(line) > MAX_LINE_BYTES:
        raise ProtocolError(f"{msg.verb} line is {len(line)} bytes, over the {MAX_LINE_BYTES}-byte limit")
    return line


def parse_line(raw: bytes | str) -> Message:
    """Parse one line (with or without its CR/LF). Strict: see the module docstring."""
    if isinstance(raw, str):
        try:
            raw = raw.encode("ascii")
        except UnicodeEncodeError:
            raise ProtocolError(f"non-ASCII characters in line {raw!r}") from None
    if len(raw) > MAX_LINE_BYTES:
        raise ProtocolError(f"line of {len(raw)} bytes is over the {MAX_LINE_BYTES}-byte limit")
    line = raw.rstrip(b"\r\n")
    shown = line.decode("ascii", "backslashreplace")
    if not line.startswith(b"$"):
        raise ProtocolError(f"line does not start with '$': {shown!r}")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise ProtocolError(f"line lacks a '*XX' checksum: {shown!r}")
    body, crc_text = line[1:star], line[star + 1:]
    try:
        got = int(crc_text.decode("ascii"), 16)
    except ValueError:
        raise ProtocolError(f"checksum {crc_text!r} is not two hex digits in {shown!r}") from None
    if any(b < 0x20 or b > 0x7E for b in body):
        raise ProtocolError(f"control or non-ASCII byte in line {shown!r}")
    want = crc8(body)
    if got != want:
        raise ProtocolError(f"bad checksum {got:02X} (computed {want:02X}) in line {shown!r}")
    parts = body.decode("ascii").split(",")
    if len(parts) < 2 or not _SEQ_RE.match(parts[0]):
        raise ProtocolError(f"line lacks '<seq>,<VERB>': {shown!r}")
    fields: dict[str, str] = {}
    for part in parts[2:]:
        key, eq, value = part.partition("=")
        if not eq:
            raise ProtocolError(f"field {part!r} is not key=value in {shown!r}")
        if key in fields:
            raise ProtocolError(f"field {key!r} repeated in {shown!r}")
        fields[key] = value
    msg = Message(int(parts[0]), parts[1], fields)
    validate(msg, shown)
    return msg


def validate_reply(msg: Message, line: str = "") -> None:
    """Raise `ProtocolError` unless an ACK/NAK names a known command and an ACK carries that command's
    `ACK_FIELDS` (a line can pass its checksum and the grammar and still lack what the reply must say)."""
    if msg.verb not in ("ACK", "NAK"):
        return
    where = line or f"{msg.verb} message"
    cmd = msg.fields.get("cmd")
    if cmd not in COMMANDS:
        raise ProtocolError(f"{msg.verb} to unknown command {cmd!r} in {where!r}")
    if msg.verb == "ACK":
        for key in ACK_FIELDS[cmd]:
            if key not in msg.fields:
                raise ProtocolError(f"ACK to {cmd} lacks required field {key!r} in {where!r}")


_REPLY_RE = re.compile(rb"\$[0-9]{1,5},(?:ACK|NAK),(?:[^*]*,)?re=([0-9]{1,5})[,*]")


def reply_seq_hint(raw: bytes) -> int | None:
    """The `re=` of a line that looks like an ACK/NAK but failed to parse (bad checksum, missing field), or
    None. Only a hint (the damage may be anywhere): use it to retry a command sooner, never to act on."""
    m = _REPLY_RE.match(raw.rstrip(b"\r\n"))
    return int(m.group(1)) if m else None


def seq_gap(previous: int, current: int) -> int:
    """Lines missed between two sequence numbers of one sender (0 when consecutive), wrap-aware."""
    return (current - previous - 1) % SEQ_MODULO


__all__ = [
    "ACK_FIELDS",
    "BOX_MESSAGES",
    "COMMANDS",
    "MAX_LINE_BYTES",
    "Message",
    "PROTOCOL_VERSION",
    "crc8",
    "format_line",
    "make_message",
    "parse_line",
    "reply_seq_hint",
    "seq_gap",
    "validate",
    "validate_reply",
]
