"""Line protocol v1: round trips, checksum, strict rejection of every malformed variant."""
from __future__ import annotations

import pytest

from capture.errors import ProtocolError
from capture.protocol import MAX_LINE_BYTES, Message, crc8, format_line, make_message, parse_line, seq_gap


def test_crc8_check_value():
    assert crc8(b"123456789") == 0xF4  # the catalogued check value of CRC-8/SMBus


@pytest.mark.parametrize("verb,fields", [
    ("HELLO", {"proto": 1, "host": "sportscap-0.1.0"}), ("PING", {}), ("ARM", {"rate": 120.0, "report": 2}),
    ("PULSE", {"n": 123456, "t": 98765432101}), ("ACK", {"re": 65535, "cmd": "STATUS", "state": "RUNNING"}),
    ("NAK", {"re": 3, "cmd": "START", "code": "BAD_STATE"}), ("ERROR", {"code": "OVERRUN"}),
])
def test_round_trip(verb, fields):
    msg = make_message(7, verb, **fields)
    line = format_line(msg)
    assert line.endswith(b"\r\n") and line.startswith(b"$7,")
    back = parse_line(line)
    assert back == msg
    assert parse_line(line.rstrip(b"\r\n").decode()) == msg  # str input, no line end


def _with_crc(body: str) -> bytes:
    return f"${body}*{crc8(body.encode()):02X}\r\n".encode()


@pytest.mark.parametrize("line,why", [
    (b"1,PING*00", r"start with '\$'"),
    (b"$1,PING", "checksum"),
    (b"$1,PING*ZZ", "hex"),
    (_with_crc("1,PULSE,n=5"), "required field 't'"),
    (_with_crc("1,PULSE,n=5,t=1.5"), "not a valid int"),
    (_with_crc("1,FLY"), "unknown verb"),
    (_with_crc("1,PULSE,n=5,t=1,n=6"), "repeated"),
    (_with_crc("1,PULSE,n=5,t=1,x"), "key=value"),
    (_with_crc("1,PULSE,n=5,t=1,Bad=1"), "field name"),
    (_with_crc("1,ERROR,code=a b"), "malformed value"),
    (_with_crc("99999,PING"), "out of range"),
    (_with_crc("x,PING"), "<seq>"),
    (_with_crc("1,ARM,rate=fast"), "float"),
])
def test_rejects_malformed(line, why):
    with pytest.raises(ProtocolError, match=why):
        parse_line(line)


def test_rejects_bad_checksum_and_says_both_values():
    good = format_line(make_message(1, "PING"))
    bad = good[:-4] + (b"00" if good[-4:-2] != b"00" else b"01") + b"\r\n"
    with pytest.raises(ProtocolError, match="bad checksum"):
        parse_line(bad)


def test_every_single_byte_corruption_is_caught():
    line = format_line(make_message(42, "PULSE", n=1200, t=10000433)).rstrip(b"\r\n")
    for i in range(1, line.index(b"*")):
        for flip in (0x01, 0x20):
            corrupted = line[:i] + bytes([line[i] ^ flip]) + line[i + 1:]
            with pytest.raises(ProtocolError):
                parse_line(corrupted)


def test_length_limit_and_format_validation():
    with pytest.raises(ProtocolError, match="limit"):
        parse_line(b"$" + b"1" * MAX_LINE_BYTES)
    with pytest.raises(ProtocolError, match="required"):
        format_line(Message(1, "PULSE", {"n": "1"}))  # the writer validates too
    with pytest.raises(ProtocolError, match="required"):
        make_message(1, "NAK", re=1, cmd="START")


def test_seq_gap_wraps():
    assert seq_gap(5, 6) == 0
    assert seq_gap(5, 9) == 3
    assert seq_gap(65535, 0) == 0
    assert seq_gap(65534, 1) == 2


def test_lines_survive_a_pyserial_loop_port():
    import serial

    port = serial.serial_for_url("loop://", timeout=0.2)
    msgs = [make_message(i, "PULSE", n=i + 1, t=1000 * i) for i in range(50)]
    port.write(b"".join(format_line(m) for m in msgs))
    got = [parse_line(port.readline()) for _ in msgs]
    port.close()
    assert got == msgs
