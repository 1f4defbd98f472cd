"""Pure-Python structural check of a C3D file, run before ezc3d touches it.

ezc3d (without ``ignore_bad_formatting``) still hangs, exhausts memory or segfaults on some
corrupt files (measured: single byte flips in the parameter section of ``pc_real.c3d``). This
module walks the header and the parameter section with bounds checks, decodes the few
parameters that size the data section, and compares that size with the file's. A file that
fails here gets a clean :class:`gaitopt.errors.InputFileError`; one that passes is then read by
ezc3d in a child process (see :mod:`gaitopt.io.c3d`).

Standard library only and outside :mod:`gaitopt.io` (whose package import pulls in numpy and the
readers/writers: 0.23 s), so that ``gaitopt batch`` reads the C3D flags of a whole study
(:func:`gaitopt.batch.discover_trials`) without loading them in the parent process, which then
leaves the cores to the workers starting beside it.

C3D layout (c3d.org, "The C3D File Format User Guide"): 512-byte blocks; block 1 the header
(byte 0 the parameter block number, byte 1 the key 0x50); the parameter section starts with
4 bytes (number of blocks in byte 2, processor type 84 Intel / 85 DEC / 86 MIPS in byte 3),
then group and parameter records chained by a signed 16-bit offset.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from gaitopt.errors import InputFileError, UnsupportedFileError

__all__ = ["C3DLayout", "check_c3d_structure", "integer_analog_offsets"]

_PROC = {84: "Intel", 85: "DEC", 86: "MIPS"}


@dataclass(frozen=True)
class C3DLayout:
    """What the structural check found.

    Attributes
    ----------
    processor : {"Intel", "DEC", "MIPS"}
    n_points, analog_per_frame, first_frame, last_frame : int
        From the header (analog samples of all channels per 3D frame).
    float_storage : bool
        Header scale factor negative: data stored as 32-bit floats.
    data_start_block : int
    parameters : dict
        ``{"GROUP:NAME": value}`` for the integer/float/char parameters decoded (first values).
    expected_bytes : int
        File size implied by header and parameters.
    records : dict
        ``{"GROUP:NAME": (type, dims, data offset)}``: where each parameter's values start in the file, its data type
        (-1 char, 1 byte, 2 int16, 4 float) and dimensions.
    """

    processor: str
    n_points: int
    analog_per_frame: int
    first_frame: int
    last_frame: int
    float_storage: bool
    data_start_block: int
    parameters: dict = field(default_factory=dict)
    expected_bytes: int = 0
    records: dict = field(default_factory=dict)


def _float_at(b: bytes, off: int, dec: bool) -> float:
    """The 32-bit float at ``off``: IEEE little-endian, or DEC (its two 16-bit words swapped, 4 times the value)."""
    raw = b[off:off + 4]
    if dec:
        return struct.unpack("<f", raw[2:4] + raw[0:2])[0] / 4.0
    return struct.unpack("<f", raw)[0]


def _bad(path, what: str) -> InputFileError:
    return InputFileError(f"{path}: corrupt C3D file: {what}; re-export it from the capture software")


def check_c3d_structure(path: str | Path, data: bytes | None = None) -> C3DLayout:
    """Check header, parameter section and data size of a C3D file.

    Parameters
    ----------
    path : str or pathlib.Path
    data : bytes, optional
        The file's bytes (read from ``path`` when omitted).

    Returns
    -------
    C3DLayout

    Raises
    ------
    gaitopt.errors.UnsupportedFileError
        MIPS (SGI) processor type.
    gaitopt.errors.InputFileError
        Empty, truncated or structurally corrupt file.
    """
    path = Path(path)
    b = path.read_bytes() if data is None else data
    try:
        return _check(path, b)
    except (struct.error, IndexError, ValueError, OverflowError) as e:
        raise _bad(path, f"unreadable header or parameter section ({type(e).__name__})") from None


def _check(path: Path, b: bytes) -> C3DLayout:
    n = len(b)
    if n == 0:
        raise InputFileError(f"{path}: C3D file is empty (0 bytes)")
    if n < 1024:
        raise _bad(path, f"only {n} bytes, shorter than header plus one parameter block")
    if b[1] != 0x50:
        raise InputFileError(f"{path}: not a C3D file (header key byte is {b[1]:#x}, expected 0x50)")
    pblock = b[0]
    if pblock < 2:
        raise _bad(path, f"parameter block number {pblock} in the header")
    p0 = (pblock - 1) * 512
    if p0 + 4 > n:
        raise _bad(path, "the parameter section starts past the end of the file")
    proc = b[p0 + 3]
    if proc not in _PROC:
        raise _bad(path, f"unknown processor type {proc} (expected 84 Intel, 85 DEC or 86 MIPS)")
    if proc == 86:
        raise UnsupportedFileError(
            f"{path}: unsupported processor type MIPS (SGI, big-endian) C3D; convert it to Intel "
            "format (e.g. with Mokka or the capture software) and try again"
        )
    dec = proc == 85
    i16 = struct.Struct("<h")
    u16 = struct.Struct("<H")

    def word(off: int) -> int:
        return u16.unpack_from(b, off)[0]

    def flt(off: int) -> float:
        return _float_at(b, off, dec)

    n_points = word(2)
    analog_per_frame = word(4)
    first = word(6)
    last = word(8)
    scale = flt(12)
    dstart = word(16)
    rate = flt(20)
    if dstart < pblock + 1:
        raise _bad(path, f"data starts at block {dstart}, inside the header or parameter section")

    # Walk the parameter records.
    pend = min(n, (dstart - 1) * 512)
    if pend <= p0 + 4:
        raise _bad(path, "empty parameter section")
    groups: dict = {}
    params: dict = {}
    pos = p0 + 4
    count = 0
    while True:
        if pos + 2 > pend:
            break  # ran to the end of the section without an explicit terminator
        nlen = struct.unpack_from("<b", b, pos)[0]
        gid = struct.unpack_from("<b", b, pos + 1)[0]
        nlen_abs = abs(nlen)
        if nlen == 0 or gid == 0:
            break
        count += 1
        if count > 100000:
            raise _bad(path, "too many parameter records")
        name_end = pos + 2 + nlen_abs
        if name_end + 2 > pend:
            raise _bad(path, f"parameter record at byte {pos} runs past the parameter section")
        name = b[pos + 2:name_end].decode("latin-1").strip().upper()
        off = i16.unpack_from(b, name_end)[0]
        nxt = name_end + off if off != 0 else None
        if nxt is not None and (nxt <= name_end or nxt > pend + 512):
            raise _bad(path, f"parameter {name!r}: offset to the next record points outside the section")
        rec_end = min(nxt if nxt is not None else pend, n)
        q = name_end + 2
        if gid < 0:
            groups[-gid] = name
        else:
            if q + 2 > rec_end:
                raise _bad(path, f"parameter {name!r}: record too short")
            ptype = struct.unpack_from("<b", b, q)[0]
            ndim = b[q + 1]
            if ptype not in (-1, 1, 2, 4):
                raise _bad(path, f"parameter {name!r}: data type {ptype} (expected -1, 1, 2 or 4)")
            if ndim > 7:
                raise _bad(path, f"parameter {name!r}: {ndim} dimensions")
            dims = list(b[q + 2:q + 2 + ndim])
            q += 2 + ndim
            size = abs(ptype)
            for d in dims:
                size *= d
            if q + size > rec_end:
                raise _bad(path, f"parameter {name!r}: its {dims} values run past its record")
            params[(gid, name)] = (ptype, dims, q)
            q += size
        if q + 1 > rec_end:
            raise _bad(path, f"record {name!r} has no description length")
        if q + 1 + b[q] > rec_end:
            raise _bad(path, f"record {name!r}: its description runs past its record")
        if nxt is None:
            break
        pos = nxt

    decoded: dict = {}
    for (gid, name), (ptype, dims, q) in params.items():
        g = groups.get(gid)
        if g is None:
            continue
        key = f"{g}:{name}"
        if ptype == 2 and (not dims or dims[0] > 0):
            decoded[key] = i16.unpack_from(b, q)[0]
        elif ptype == 4 and (not dims or dims[0] > 0):
            decoded[key] = flt(q)
        elif ptype == 1 and (not dims or dims[0] > 0):
            decoded[key] = b[q]
    if not groups:
        raise InputFileError(
            f"{path}: C3D file has an empty parameter section and no frames of data to read "
            f"(header: {n_points} points, {analog_per_frame} analog samples per frame); re-export the trial"
        )
    required = ("POINT", "ANALOG") if analog_per_frame else ("POINT",)
    for must in required:
        if must not in groups.values():
            raise _bad(path, f"no {must} group in the parameter section")
    if "POINT:USED" not in decoded:
        raise _bad(path, "no POINT:USED parameter")
    p_used = decoded["POINT:USED"] & 0xFFFF
    if p_used != n_points:
        raise _bad(path, f"header says {n_points} points but POINT:USED is {p_used}")
    a_used = decoded.get("ANALOG:USED", 0) & 0xFFFF
    if a_used and analog_per_frame and analog_per_frame % a_used:
        raise _bad(path, f"header analog samples per frame {analog_per_frame} is not a multiple of ANALOG:USED {a_used}")
    # Parameters ezc3d 1.7 dereferences without checking: with analog data, a missing ANALOG:SCALE
    # or ANALOG:OFFSET segfaults it (measured by renaming each parameter of pc_real.c3d in turn;
    # every other missing parameter gave a clean exception or a default).
    present = {f"{groups[g]}:{nm}" for (g, nm) in params if g in groups}
    if a_used and analog_per_frame:
        for key in ("ANALOG:SCALE", "ANALOG:OFFSET"):
            if key not in present:
                raise _bad(path, f"required parameter {key} is missing ({a_used} analog channels need it)")
    float_storage = scale < 0
    if not (abs(scale) < 1e30) or scale != scale:
        raise _bad(path, f"point scale factor {scale!r} in the header")
    if rate != rate or rate < 0 or rate > 1e7:
        raise _bad(path, f"frame rate {rate!r} in the header")
    n_frames = last - first + 1 if last >= first else 0
    n_frames_eff = n_frames  # files with more than 65535 frames can only be larger than this
    s = 4 if float_storage else 2
    frame_bytes = n_points * 4 * s + analog_per_frame * s
    expected = (dstart - 1) * 512 + n_frames_eff * frame_bytes
    if expected > n:
        raise InputFileError(
            f"{path}: C3D file is truncated or its header is corrupt: {n_frames_eff} frames of {frame_bytes} bytes "
            f"need {expected} bytes, the file has {n}; re-export or re-copy the file"
        )
    return C3DLayout(
        processor=_PROC[proc], n_points=n_points, analog_per_frame=analog_per_frame, first_frame=first,
        last_frame=last, float_storage=float_storage, data_start_block=dstart, parameters=decoded,
        expected_bytes=expected, records={f"{groups[g]}:{nm}": rec for (g, nm), rec in params.items() if g in groups},
    )


def integer_analog_offsets(data: bytes, layout: C3DLayout) -> tuple[bytes, str] | None:
    """The file's bytes with a float ``ANALOG:OFFSET`` stored as integers, as the C3D standard has it, and a note.

    Some writers store the analog offsets as 32-bit floats, which ezc3d refuses ("OFFSET parameter is not an INT").
    The offsets are ADC counts: rounded to int16 and written in the parameter's own record, its 2 bytes per value
    saved added to the record's description (padding), so that no other record moves.  None when the parameter is not
    stored as floats, its values are not whole counts within 0.01 or outside int16, or the description has no room
    (255 bytes).

    Parameters
    ----------
    data : bytes
        The file's bytes.
    layout : C3DLayout
        :func:`check_c3d_structure` of them.
    """
    rec = layout.records.get("ANALOG:OFFSET")
    if rec is None or rec[0] != 4:
        return None
    _, dims, d0 = rec
    n = 1
    for d in dims:
        n *= d
    dec = layout.processor == "DEC"
    vals = [_float_at(data, d0 + 4 * i, dec) for i in range(n)]
    ints = [round(v) for v in vals]
    desc_len = data[d0 + 4 * n]
    if (any(abs(v - k) > 0.01 for v, k in zip(vals, ints)) or any(not -32768 <= k <= 32767 for k in ints)
            or desc_len + 2 * n > 255):
        return None
    q = d0 - 2 - len(dims)  # the record's type byte
    desc = data[d0 + 4 * n + 1:d0 + 4 * n + 1 + desc_len]
    record = bytes([2, len(dims)]) + bytes(dims) + struct.pack(f"<{n}h", *ints) + bytes([desc_len + 2 * n]) + desc + b" " * (2 * n)
    patched = data[:q] + record + data[d0 + 4 * n + 1 + desc_len:]
    assert len(patched) == len(data)
    return patched, (f"ANALOG:OFFSET stored as floats (the standard has integers): read as the integers {ints[:8]}"
                     + (" ..." if n > 8 else ""))
