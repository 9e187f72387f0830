"""Vicon Nexus remote trigger over UDP: start and stop a Nexus capture, and hear the ones Nexus announces.

Nexus (Capture panel, remote triggering over the network) takes one small XML document per UDP datagram,
by default on port 30 of the broadcast address (`255.255.255.255:30`; labs often set another port):

    <?xml version="1.0" encoding="UTF-8" standalone="no" ?>
    <CaptureStart><Name VALUE="Dive01"/><Notes VALUE=""/><Description VALUE=""/>
      <DatabasePath VALUE="D:/Lab/Diving/Session 1/"/><Delay VALUE="0"/><PacketID VALUE="734211"/></CaptureStart>
    <CaptureStop RESULT="SUCCESS"><Name VALUE="Dive01"/><DatabasePath VALUE="..."/><Delay VALUE="0"/>
      <PacketID VALUE="734212"/></CaptureStop>

`Delay` is in milliseconds; `RESULT` is SUCCESS (keep the trial) or CANCEL. Nexus ignores a packet whose
PacketID it has already seen, so every packet gets a new id (increasing, seeded from the clock so that a
later run does not reuse one), and sending the same packet several times (`repeats`; UDP may drop one) is
harmless. When set to announce its own captures, Nexus sends the same documents (plus HostName,
ProcessID, Timecode); `ViconListener` receives them, drops repeated ids, and reads a `CaptureComplete`
root as a stop too.

Every packet sent or received, and every malformed one, is appended to a JSON-lines log (host monotonic
`t` and Unix `wall` time; format `sportscap.viconlog`), so a session keeps when the mocap was told to start.
"""
from __future__ import annotations

import socket
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path

from capture.errors import CaptureError
from capture.synclog import EventLog
from core.errors import UserInputError

__all__ = ["DEFAULT_ADDRESS", "TriggerPacket", "ViconListener", "ViconPacketError", "ViconTrigger",
           "ViconTriggerError", "decode_packet", "encode_packet", "parse_address"]

DEFAULT_ADDRESS = "255.255.255.255:30"
LOG_FORMAT = "sportscap.viconlog"
MAX_DATAGRAM = 65507
_ROOTS = {"CaptureStart": "start", "CaptureStop": "stop", "CaptureComplete": "stop"}
_XML_HEAD = '<?xml version="1.0" encoding="UTF-8" standalone="no" ?>'


class ViconTriggerError(CaptureError):
    """The trigger cannot be sent or received (unresolvable host, port in use or not allowed, timeout)."""


class ViconPacketError(CaptureError):
    """A datagram that is not a Nexus trigger document."""


@dataclass(frozen=True)
class TriggerPacket:
    """One trigger document. kind: "start" or "stop"; delay_ms: Nexus waits this long before acting;
    result: "SUCCESS" or "CANCEL" (stops only); host_name / process_id / timecode: set by Nexus's own."""

    kind: str
    name: str
    packet_id: int
    database_path: str = ""
    delay_ms: int = 0
    notes: str = ""
    description: str = ""
    result: str = "SUCCESS"
    host_name: str = ""
    process_id: str = ""
    timecode: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def parse_address(text: str, *, default_port: int = 30) -> tuple[str, int]:
    """'HOST:PORT' (or 'HOST', port `default_port`) -> (host, port); one-line error if malformed."""
    text = (text or "").strip()
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = text, str(default_port)
    if not host:
        raise UserInputError(f"Vicon address {text!r}: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}")
    try:
        port = int(port_s)
    except ValueError:
        raise UserInputError(f"Vicon address {text!r}: port {port_s!r} is not a number") from None
    if not 0 < port < 65536:
        raise UserInputError(f"Vicon address {text!r}: port {port} is outside 1..65535")
    return host, port


def encode_packet(p: TriggerPacket) -> bytes:
    """The UTF-8 document for `p` (values XML-escaped), the element order Nexus writes."""
    if p.kind not in ("start", "stop"):
        raise UserInputError(f"trigger kind must be 'start' or 'stop', got {p.kind!r}")
    if p.result not in ("SUCCESS", "CANCEL"):
        raise UserInputError(f"trigger result must be SUCCESS or CANCEL, got {p.result!r}")
    root = ET.Element("CaptureStart") if p.kind == "start" else ET.Element("CaptureStop", RESULT=p.result)
    fields = [("Name", p.name)]
    if p.kind == "start":
        fields += [("Notes", p.notes), ("Description", p.description)]
    fields += [("DatabasePath", p.database_path), ("Delay", str(int(p.delay_ms))), ("PacketID", str(int(p.packet_id)))]
    for tag, value in fields:
        ET.SubElement(root, tag, VALUE=value)
    data = (_XML_HEAD + ET.tostring(root, encoding="unicode")).encode("utf-8")
    if len(data) > MAX_DATAGRAM:
        raise UserInputError(f"trigger packet of {len(data)} bytes does not fit one UDP datagram")
    return data


def decode_packet(data: bytes) -> TriggerPacket:
    """Parse one datagram (trailing NUL or space padding allowed); ViconPacketError says what is wrong."""
    text = data.rstrip(b"\x00 \t\r\n").decode("utf-8", errors="replace").lstrip("\ufeff \t\r\n")
    if "<!DOCTYPE" in text or "<!ENTITY" in text:  # Nexus never sends them; refusing keeps parsing bounded
        raise ViconPacketError("trigger packet with a DOCTYPE/ENTITY declaration refused")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ViconPacketError(f"not an XML trigger document ({exc})") from None
    kind = _ROOTS.get(root.tag)
    if kind is None:
        raise ViconPacketError(f"unknown trigger document <{root.tag}> (expected CaptureStart or CaptureStop)")
    values = {child.tag: child.get("VALUE", "") for child in root}

    def number(tag: str, default: int | None) -> int:
        raw = values.get(tag)
        if raw in (None, ""):
            if default is None:
                raise ViconPacketError(f"<{root.tag}> without {tag}")
            return default
        try:
            return int(raw)
        except ValueError:
            raise ViconPacketError(f"<{root.tag}> {tag} {raw!r} is not an integer") from None

    return TriggerPacket(kind=kind, name=values.get("Name", ""), packet_id=number("PacketID", None),
                         database_path=values.get("DatabasePath", ""), delay_ms=number("Delay", 0),
                         notes=values.get("Notes", ""), description=values.get("Description", ""),
                         result=root.get("RESULT", "SUCCESS") if kind == "stop" else "SUCCESS",
                         host_name=values.get("HostName", ""), process_id=values.get("ProcessID", ""),
                         timecode=values.get("Timecode", ""))


class _UdpEnd:
    """A UDP socket and its optional log, closed together (context manager)."""

    _sock: socket.socket
    log: EventLog | None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._sock.close()
        if self.log is not None:
            self.log.close()


class ViconTrigger(_UdpEnd):
    """Sends CaptureStart / CaptureStop to Nexus at `address` ('HOST:PORT'; broadcast allowed).

    Use as a context manager or call `close()`. Each packet is sent `repeats` times `repeat_gap_s` apart
    (same PacketID, so Nexus acts once) and logged to `log_path` when given."""

    def __init__(self, address: str = DEFAULT_ADDRESS, *, log_path: str | Path | None = None, repeats: int = 3,
                 repeat_gap_s: float = 0.002, first_packet_id: int | None = None):
        self.address = address
        host, port = parse_address(address)
        if repeats < 1:
            raise UserInputError(f"repeats must be >= 1, got {repeats}")
        try:
            infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise ViconTriggerError(f"Vicon host {host!r} cannot be resolved ({exc.strerror})") from None
        self._target = infos[0][4]
        self._repeats, self._gap = int(repeats), float(repeat_gap_s)
        self._next_id = int(time.time() * 1000) % 2_000_000_000 if first_packet_id is None else int(first_packet_id)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.log = EventLog(log_path, log_format=LOG_FORMAT) if log_path is not None else None
        self.sent: list[tuple[float, TriggerPacket]] = []   # (host monotonic s of the first copy, packet)

    def _send(self, packet: TriggerPacket) -> TriggerPacket:
        if not packet.name.strip():
            raise UserInputError("the Nexus trial name must not be empty")
        data = encode_packet(packet)
        t0 = None
        for i in range(self._repeats):
            try:
                self._sock.sendto(data, self._target)
            except OSError as exc:
                raise ViconTriggerError(f"sending the {packet.kind} packet to {self.address} failed "
                                        f"({exc.strerror or exc})") from None
            t0 = time.monotonic() if t0 is None else t0
            if i + 1 < self._repeats:
                time.sleep(self._gap)
        if self.log is not None:
            self.log.write({"dir": "tx", "to": self.address, "repeats": self._repeats, "packet": packet.to_dict()}, t=t0)
        self.sent.append((t0, packet))
        return packet

    def _packet_id(self) -> int:
        pid, self._next_id = self._next_id, self._next_id + 1
        return pid

    def start(self, name: str, *, database_path: str = "", notes: str = "", description: str = "",
              delay_ms: int = 0) -> TriggerPacket:
        """Tell Nexus to start capturing trial `name` (into `database_path`, Nexus's session folder)."""
        return self._send(TriggerPacket("start", name, self._packet_id(), database_path, int(delay_ms), notes,
                                        description))

    def stop(self, name: str, *, database_path: str = "", delay_ms: int = 0, cancel: bool = False) -> TriggerPacket:
        """Tell Nexus to stop trial `name`; `cancel` discards it (RESULT="CANCEL")."""
        return self._send(TriggerPacket("stop", name, self._packet_id(), database_path, int(delay_ms),
                                        result="CANCEL" if cancel else "SUCCESS"))


class ViconListener(_UdpEnd):
    """Receives trigger documents on UDP `port` (all interfaces unless `host`); repeated PacketIDs are dropped,
    malformed datagrams logged and skipped. `port=0` binds a free port (see `.port`)."""

    def __init__(self, port: int = 30, *, host: str = "", log_path: str | Path | None = None):
        if not 0 <= int(port) < 65536:
            raise UserInputError(f"UDP port {port} is outside 1..65535")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, int(port)))
        except PermissionError:
            self._sock.close()
            raise ViconTriggerError(f"listening on UDP port {port} needs administrator rights here",
                                    hint="set Nexus to a port above 1023 and pass it with --port") from None
        except OSError as exc:
            self._sock.close()
            raise ViconTriggerError(f"cannot listen on UDP port {port} ({exc.strerror or exc})") from None
        self.port = int(self._sock.getsockname()[1])
        self._seen: set[int] = set()
        self.rejected = 0
        self.log = EventLog(log_path, log_format=LOG_FORMAT) if log_path is not None else None

    def receive(self, timeout_s: float | None = None) -> tuple[float, TriggerPacket] | None:
        """The next new packet as (host monotonic s at arrival, packet), or None after `timeout_s`."""
        deadline = None if timeout_s is None else time.monotonic() + max(0.0, timeout_s)
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            self._sock.settimeout(left)
            try:
                data, sender = self._sock.recvfrom(MAX_DATAGRAM + 1)
            except (socket.timeout, TimeoutError):
                return None
            t = time.monotonic()
            try:
                packet = decode_packet(data)
            except ViconPacketError as exc:
                self.rejected += 1
                if self.log is not None:
                    self.log.write({"dir": "rx", "from": f"{sender[0]}:{sender[1]}", "bad": str(exc)}, t=t)
                continue
            if packet.packet_id in self._seen:
                continue
            self._seen.add(packet.packet_id)
            if self.log is not None:
                self.log.write({"dir": "rx", "from": f"{sender[0]}:{sender[1]}", "packet": packet.to_dict()}, t=t)
            return t, packet

    def wait_for(self, kind: str, timeout_s: float) -> tuple[float, TriggerPacket]:
        """The next packet of `kind` ("start" / "stop"), skipping others; ViconTriggerError after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            got = self.receive(left)
            if got is not None and got[1].kind == kind:
                return got
        raise ViconTriggerError(f"no Vicon capture {kind} packet on UDP port {self.port} within {timeout_s:g} s",
                                hint="check Nexus's remote-trigger settings (port, 'send' enabled) and the firewall")
