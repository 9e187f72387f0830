"""The C3D header, read without ezc3d: the cheap sanity checks every file passes before a parser sees it.

No third-party imports: the safe reader's parent process checks untrusted files with it (`safe_read.precheck`)
and the parser (`c3d_parse`) records it.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from mocap_ingest.errors import C3DFormatError

__all__ = ["C3DHeader", "read_header"]

_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}


@dataclass(frozen=True)
class C3DHeader:
    """Facts from the 512-byte C3D header and the parameter-section start, read without ezc3d."""

    size: int                 # file size, bytes
    param_block: int          # 1-based 512-byte block of the parameter section
    processor: str            # Intel, DEC or MIPS
    num_points: int
    analog_per_frame: int     # analog samples per point frame (all channels)
    first_frame: int          # 0-based (the header stores it 1-based)
    last_frame: int           # 0-based, inclusive; 65534 means "clipped, see TRIAL:ACTUAL_END_FIELD"
    data_block: int           # 1-based block where the data starts
    is_float: bool            # POINT:SCALE < 0 in the header
    rate_hz: float

    @property
    def num_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    @property
    def expected_data_bytes(self) -> int:
        word = 4 if self.is_float else 2
        return max(self.num_frames, 0) * (4 * self.num_points + self.analog_per_frame) * word


def read_header(path: str | Path, head: bytes | None = None) -> C3DHeader:
    """Parse the C3D header (cheap sanity checks before ezc3d sees the file); C3DFormatError if it is not one."""
    path = Path(path)
    if head is None:
        with open(path, "rb") as fh:
            head = fh.read(512)
            size = path.stat().st_size
            pblock = head[0] if head else 0
            fh.seek(max(pblock - 1, 0) * 512)
            phead = fh.read(4)
    else:
        size = len(head)
        pblock = head[0] if head else 0
        phead = head[max(pblock - 1, 0) * 512: max(pblock - 1, 0) * 512 + 4]
    if size == 0:
        raise C3DFormatError("empty file (0 bytes)", path=path)
    if len(head) < 512 or head[1] != 0x50:
        first = head[:8].hex(" ")
        raise C3DFormatError(f"not a C3D file (first bytes {first})", path=path,
                             hint="a C3D file has 0x50 at byte 1")
    if pblock < 2 or len(phead) < 4:
        raise C3DFormatError(f"damaged header: parameter section at block {pblock} of a {size}-byte file", path=path)
    proc = _PROCESSORS.get(phead[3])
    if proc is None:
        raise C3DFormatError(f"damaged parameter section (processor byte {phead[3]})", path=path)
    if proc == "MIPS":
        raise C3DFormatError("MIPS/SGI (big-endian) C3D is not supported by the reader", path=path,
                             hint="re-export the file from the capture software as Intel/PC C3D")
    npts, nanalog, first1, last1, _gap, _scale, dstart, _ = struct.unpack_from("<HHHHHfHH", head, 2)
    if proc == "DEC":  # DEC F-float: swap 16-bit words, exponent bias differs by 2 (divide by 4)
        b = head[12:16]
        scale = struct.unpack("<f", bytes([b[2], b[3], b[0], b[1]]))[0] / 4.0
        b = head[20:24]
        rate = struct.unpack("<f", bytes([b[2], b[3], b[0], b[1]]))[0] / 4.0
    else:
        scale = struct.unpack_from("<f", head, 12)[0]
        rate = struct.unpack_from("<f", head, 20)[0]
    return C3DHeader(size=size, param_block=pblock, processor=proc, num_points=npts, analog_per_frame=nanalog,
                     first_frame=max(first1 - 1, 0), last_frame=last1 - 1, data_block=dstart,
                     is_float=scale < 0, rate_hz=float(rate))
