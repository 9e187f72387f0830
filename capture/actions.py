"""What the `sportscap capture` commands call beyond `capture.session` (record, probe, calibrate, pose: one call
each, a summary dict): the sync-box simulator, frame alignment and the Vicon trigger tools (parse in the
command, work here, print there). `None` options take the library's defaults (`BoxParams`, `FaultPlan`,
`align_frames`)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from capture.boxsim import BoxParams
from capture.vicon_udp import TriggerPacket
from core.options import given

__all__ = ["Alignment", "BoxSimulation", "LISTEN_SECONDS", "ViconHeard", "ViconSent", "align", "listen_vicon",
           "send_vicon", "simulate_box"]

MAX_RATE_HZ = 2000.0   # the box firmware's highest pulse rate
LISTEN_SECONDS = 30.0  # how long `vicon-listen` waits for Nexus's packets unless told


@dataclass(frozen=True)
class BoxSimulation:
    link: Path           # the port to connect to (a symlink to the pty)
    params: BoxParams


def simulate_box(*, link: str | Path | None = None, report: Callable[..., None] | None = None,
                 should_stop: Callable[[], bool] | None = None, rate_hz: float | None = None,
                 drift_ppm: float | None = None, offset_s: float | None = None, disconnect_at: int | None = None,
                 disconnect_for_s: float | None = None, corrupt_every: int | None = None,
                 drop_every: int | None = None) -> BoxSimulation:
    """Serve a simulated sync box on a pty until SIGTERM, Ctrl-C or `should_stop()`; returns what was served.

    link: the port name to create (default: one in a temporary folder, removed after). report(sim, kind,
    *values): 'ready' once the box listens, then its events. None options: `BoxParams`' / `FaultPlan`'s defaults.
    """
    import signal
    import tempfile
    import threading

    from capture import boxsim
    from capture.boxsim import FaultPlan
    from core.errors import UserInputError

    faults = FaultPlan(disconnect_at_pulse=disconnect_at, **given(disconnect_for_s=disconnect_for_s,
                                                                  corrupt_every=corrupt_every, drop_every=drop_every))
    params = BoxParams(t0=time.monotonic(), faults=faults, **given(rate_hz=rate_hz, drift_ppm=drift_ppm,
                                                                    offset_s=offset_s))
    if not 0 < params.rate_hz <= MAX_RATE_HZ:
        raise UserInputError(f"--rate must lie in (0, {MAX_RATE_HZ:g}] Hz, got {params.rate_hz}")
    tmp = None
    if link is None:
        tmp = tempfile.TemporaryDirectory(prefix="sportscap-box-")
        link = Path(tmp.name) / "box"
    sim = BoxSimulation(Path(link), params)
    stop = threading.Event()
    before = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        boxsim.serve_forever(params=params, link=str(link),
                             should_stop=lambda: stop.is_set() or (should_stop is not None and should_stop()),
                             report=None if report is None else (lambda kind, *values: report(sim, kind, *values)))
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, before)
        Path(link).unlink(missing_ok=True)
        if tmp is not None:
            tmp.cleanup()
    return sim


@dataclass(frozen=True, eq=False)
class Alignment:
    path: Path                    # SESSION/alignment.csv
    summary: dict[str, Any]       # `FrameAlignment.summary()`

    def to_dict(self) -> dict[str, Any]:
        return {**self.summary, "alignment": str(self.path)}


def align(session: str | Path, *, first_pulse: int | None = None,
          mocap_frames_per_pulse: int | None = None) -> Alignment:
    """Map a recorded session's video frames to mocap frames; writes SESSION/alignment.csv. None options:
    `align_frames`' defaults."""
    from capture import align as _align

    al = _align.align_session(session, **given(first_pulse=first_pulse, mocap_frames_per_pulse=mocap_frames_per_pulse))
    path = _align.write_alignment_csv(al, Path(session) / "alignment.csv")
    return Alignment(path, al.summary())


@dataclass(frozen=True)
class ViconSent:
    action: str                   # start | stop
    to: str                       # HOST:PORT
    packet: TriggerPacket

    def to_dict(self) -> dict[str, Any]:
        return {"to": self.to, **self.packet.to_dict()}


def send_vicon(action: str, *, name: str, to: str | None = None, path: str | None = None,
               delay_ms: int | None = None, cancel: bool = False, log: str | Path | None = None) -> ViconSent:
    """Send Nexus's UDP remote-trigger packet: CaptureStart ('start') or CaptureStop ('stop'; `cancel`: discard).
    None options: `ViconTrigger`'s defaults (to: `vicon_udp.DEFAULT_ADDRESS`, no database path, no delay)."""
    from capture.vicon_udp import ViconTrigger
    from core.errors import UserInputError

    if action not in ("start", "stop"):
        raise UserInputError(f"action must be 'start' or 'stop', got {action!r}")
    opts = given(database_path=path, delay_ms=delay_ms)
    with ViconTrigger(**given(address=to), log_path=log) as trig:
        pkt = trig.start(name, **opts) if action == "start" else trig.stop(name, cancel=cancel, **opts)
    return ViconSent(action, trig.address, pkt)


@dataclass(frozen=True)
class ViconHeard:
    port: int
    seconds: float
    packets: tuple[TriggerPacket, ...]
    rejected: int                 # malformed datagrams

    def to_dict(self) -> dict[str, Any]:
        return {"port": self.port, "packets": [p.to_dict() for p in self.packets], "rejected": self.rejected}


def listen_vicon(port: int | None = None, *, seconds: float = LISTEN_SECONDS, count: int | None = None,
                 log: str | Path | None = None,
                 on_packet: Callable[[TriggerPacket], None] | None = None) -> ViconHeard:
    """The trigger packets Nexus sends to UDP `port` (None: `ViconListener`'s, Nexus's default 30) for `seconds`
    (or until `count` of them); on_packet(p) as each arrives."""
    from capture.vicon_udp import ViconListener

    got: list[TriggerPacket] = []
    with ViconListener(**given(port=port), log_path=log) as lis:
        port = lis.port if port is None else port  # the one asked for (0: any free port) or the default
        end = time.monotonic() + seconds
        while (count is None or len(got) < count) and (left := end - time.monotonic()) > 0:
            r = lis.receive(left)
            if r is None:
                break
            got.append(r[1])
            if on_packet is not None:
                on_packet(r[1])
        rejected = lis.rejected
    return ViconHeard(port, seconds, tuple(got), rejected)
