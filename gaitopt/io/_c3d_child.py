"""Child-process side of the C3D reader: run ezc3d on one file and pickle what it returns.

Run as a script (``python _c3d_child.py FILE OUT.pickle MEM_LIMIT_BYTES``) by
:func:`gaitopt.io.c3d.read_c3d`, so that an ezc3d crash, hang or memory blow-up on a corrupt
file kills this process, never the user's interpreter. It imports only numpy and ezc3d.
``python _c3d_child.py --serve`` reads one file per request from stdin instead (a batch worker's
long-lived reader, :func:`gaitopt._c3d_spawn.read_served`).
"""

from __future__ import annotations

import os
import pickle
import sys


def _limit_memory(limit: int, *, soft_only: bool = False) -> None:
    """Limit the address space to ``limit`` bytes (the hard limit too, unless ``soft_only``: a serving child
    sets a new limit for each file)."""
    try:
        import resource

        if limit > 0:
            hard = resource.getrlimit(resource.RLIMIT_AS)[1] if soft_only else limit
            if hard != resource.RLIM_INFINITY:
                limit = min(limit, hard)
            resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    except (ImportError, ValueError, OSError):  # pragma: no cover - platform without RLIMIT_AS
        pass


def _params(c) -> dict:
    out = {}
    for g, grp in c["parameters"].items():
        if not isinstance(grp, dict):
            continue
        gd = {}
        for k, v in grp.items():
            if isinstance(v, dict) and "value" in v:
                gd[k] = v["value"]
        out[g] = gd
    return out


def _points_in_header_layout(path: str, c) -> tuple | None:
    """The points re-read with the frame layout of the C3D header when ezc3d's does not fit the file and the header's does.

    ezc3d sizes each frame from the parameters (ANALOG:USED channels × samples per frame); a file whose parameters
    were edited (an anonymiser zeroing ANALOG:USED) while the analog samples stayed in the frames is then read at the
    wrong stride, and every frame after the first is garbage.  The header's word 3 gives the analog values per frame
    the writer used: when the data section's size fits that layout (to the 512-byte block) and not ezc3d's, the
    points are decoded here with it (integer storage, Intel or DEC, or Intel float storage; residual word as in the C3D
    standard: negative = invalid, low byte × |scale| = residual).  Returns ``(points (3, M, T), residuals (1, M, T),
    note)`` or None when ezc3d's layout fits or the file is not one this can check.
    """
    import struct

    import numpy as np

    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 512 or head[1] != 0x50 or head[0] < 2:
            return None
        f.seek((head[0] - 1) * 512)
        phead = f.read(4)
        if len(phead) < 4 or phead[3] not in (84, 85):  # 84 Intel, 85 DEC (little-endian integers); MIPS is refused elsewhere
            return None
        proc = phead[3]
        f.seek(0, 2)
        size = f.tell()
    n_pts, n_an_hdr = struct.unpack_from("<2H", head, 2)
    first, last = struct.unpack_from("<2H", head, 6)
    try:  # the parameter, as ezc3d decoded it (a DEC header float is not IEEE)
        scale = float(np.asarray(c["parameters"]["POINT"]["SCALE"]["value"], dtype=float).ravel()[0])
    except (KeyError, IndexError, TypeError, ValueError):
        if proc != 84:
            return None
        (scale,) = struct.unpack_from("<f", head, 12)
    (data_block,) = struct.unpack_from("<H", head, 16)
    n_frames = last - first + 1
    d = c["data"]
    pts_e = d["points"]
    if n_frames <= 0 or data_block < 2 or pts_e.shape[1] != n_pts or pts_e.shape[2] != n_frames or not np.isfinite(scale) or scale == 0:
        return None
    an = d["analogs"]
    n_an_ezc = int(round(an.shape[1] * an.shape[2] / n_frames)) if an.ndim == 3 and n_frames else 0
    if n_an_ezc == n_an_hdr:
        return None
    word = 4 if scale < 0 else 2
    if word == 4 and proc != 84:  # DEC floats: left to ezc3d
        return None
    data = size - (data_block - 1) * 512

    def fits(n_an):
        need = n_frames * (4 * n_pts + n_an) * word
        return need <= data < need + 512

    if not fits(n_an_hdr) or fits(n_an_ezc):
        return None
    per = 4 * n_pts + n_an_hdr
    with open(path, "rb") as f:
        f.seek((data_block - 1) * 512)
        raw = np.frombuffer(f.read(n_frames * per * word), dtype="<f4" if word == 4 else "<i2").reshape(n_frames, per)
    P = raw[:, : 4 * n_pts].reshape(n_frames, n_pts, 4).astype(float)
    code = P[:, :, 3]  # the residual word (an integer, stored as float or int16): its low byte where valid
    low = np.where(code >= 0, np.mod(np.floor(code), 256), 0.0)
    if word == 2:
        P[:, :, :3] *= scale
    invalid = code < 0
    xyz = P[:, :, :3].transpose(2, 1, 0).copy()  # (3, M, T)
    xyz[:, invalid.T] = np.nan
    res = (low * abs(scale)).T[None].copy()
    res[0][invalid.T] = -1.0
    note = (f"the header gives {n_an_hdr} analog values per frame and the parameters {n_an_ezc} (ANALOG:USED channels x "
            f"samples per frame): the "
            f"file's size fits the header's frames, so the markers were read with it (with the parameters' frames every "
            f"frame after the first is misread); the analog samples, whose layout the parameters do not give, are not read")
    return xyz, res, note


def _first_string(params: dict, group: str, name: str, default: str) -> str:
    v = params.get(group, {}).get(name, {}).get("value")
    return str(v[0]) if isinstance(v, (list, tuple)) and len(v) and str(v[0]) else default


def plate_rotation(corners):
    """Plate axes -> lab (3, 3) from its corners (4, 3) in C3D order: x = c1->c0, y = c3->c0 orthogonalised, z = x × y
    (into the floor)."""
    import numpy as np

    cor = np.asarray(corners, dtype=float)
    ax, ay = cor[0] - cor[1], cor[0] - cor[3]
    az = np.cross(ax, ay)
    ay = np.cross(az, ax)
    return np.column_stack([ax / np.linalg.norm(ax), ay / np.linalg.norm(ay), az / np.linalg.norm(az)])


def _n_channels(plate_type: int) -> int:
    """Analog channels of a plate in FORCE_PLATFORM:CHANNEL: 8 for type 3 (Kistler's sensor pairs), else 6."""
    return 8 if plate_type == 3 else 6


def _platforms_type_2_3_4(c) -> list | None:
    """ezc3d's ``extract_forceplat_data`` for plates of type 2, 3 and 4, computed on the analog array at once.

    ezc3d's Python wrapper converts its per-sample vectors one call at a time (four per analog sample and plate: 0.3 s
    of the 0.4 s read of ``Vicon_analysis.c3d``'s 10,410 samples x 3 plates).  The same arithmetic as ezc3d's
    ``ForcePlatform`` (plate axes from the corners, x = c0 - c1, z = x × (c0 - c3), y = z × x; ORIGIN negated when its z is
    positive; type 4 channels through CAL_MATRIX; the moment moved by f × ORIGIN; CoP = (-m_y/f_z, m_x/f_z, 0) from the
    corners' mean, NaN where f_z is exactly 0; Tz = m - f × (-CoP)), equal to it to 1e-15 on the shared files (``tests/test_io_c3d.py``).

    Type 3 (Kistler, 8 channels fx12, fx34, fy14, fy23, fz1..fz4; ORIGIN = (a, b, az0), the sensors' offsets from the
    plate's centre and the sensor plane's height below its surface): F = (fx12 + fx34, fy14 + fy23, Σ fz),
    M = (b (fz1 + fz2 - fz3 - fz4), a (-fz1 + fz2 + fz3 - fz4), b (fx34 - fx12) + a (fy14 - fy23)) at the sensor plane,
    then moved to the surface as type 2's (Kistler's ``Mx' = Mx + Fy az0``, ``My' = My - Fx az0``).  az0 is negative in
    Kistler's convention; a file that writes it positive means the same plate (the sensors are never above the
    surface), so its sign alone is taken negative.  ezc3d negates the whole ORIGIN there as for type 2, a and b too,
    which mirrors the CoP through the plate's centre and hands the loads to the wrong foot.
    None for anything else (other plate types, parameters ezc3d would refuse): ezc3d's own extraction then runs.
    """
    import numpy as np

    pr = c["parameters"]
    fp = pr.get("FORCE_PLATFORM")
    if not isinstance(fp, dict):
        return None
    try:
        value = {k: np.asarray(fp[k]["value"]) for k in ("USED", "TYPE", "CORNERS", "ORIGIN", "CHANNEL")}
        n = int(value["USED"].ravel()[0])
        types = value["TYPE"].ravel().astype(int)
        corners = value["CORNERS"].astype(float)
        origins = value["ORIGIN"].astype(float)
        channels = value["CHANNEL"].astype(int)
        analogs = np.asarray(c["data"]["analogs"], dtype=float)
        if (n < 1 or len(types) < n or not set(types[:n].tolist()) <= {2, 3, 4} or corners.ndim != 3 or corners.shape[:2] != (3, 4)
                or corners.shape[2] < n or origins.ndim != 2 or origins.shape[0] != 3 or origins.shape[1] < n or channels.ndim != 2
                or channels.shape[0] < 6 or channels.shape[1] < n or analogs.ndim != 3 or analogs.shape[2] == 0):
            return None
        cal = np.asarray(fp["CAL_MATRIX"]["value"], dtype=float) if "CAL_MATRIX" in fp else np.zeros((0,))
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    unit_position = _first_string(pr, "POINT", "UNITS", "m")
    unit_force = _first_string(pr, "FORCE_PLATFORM", "UNITS", "N")
    out = []
    for i in range(n):
        n_ch = _n_channels(types[i])
        if channels.shape[0] < n_ch:
            return None
        ch = channels[:n_ch, i] - 1
        if ch.min() < 0 or ch.max() >= analogs.shape[1]:
            return None
        C = np.zeros((6, 6))
        if cal.ndim == 3 and cal.shape[:2] == (6, 6) and cal.shape[2] > i:
            C = cal[:, :, i]
        elif types[i] == 4:
            return None  # ezc3d refuses a type 4 plate without its calibration matrix: let it say so
        raw = analogs[0, ch].T  # (N, 6), or (N, 8) for type 3
        o = origins[:, i].copy()
        if types[i] == 3:
            fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4 = raw.T
            a, b, az0 = o[0], o[1], -abs(o[2])
            raw = np.column_stack([fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4, b * (fz1 + fz2 - fz3 - fz4),
                                   a * (-fz1 + fz2 + fz3 - fz4), b * (fx34 - fx12) + a * (fy14 - fy23)])
            origin, o = np.array([a, b, az0]), np.array([0.0, 0.0, az0])  # reported as ezc3d does; the moment moved by o
        else:
            if o[2] > 0.0:
                o = -o
            origin = o
        if types[i] == 4:
            raw = raw @ C.T
        f, m = raw[:, :3], raw[:, 3:]
        cor = corners[:, :, i].T  # (4, 3)
        R = plate_rotation(cor)
        m = m + np.cross(f, o)
        # An unloaded sample (f_z exactly 0) has no CoP: NaN there (ezc3d's division gives inf or NaN, and rotating an
        # inf makes NaN with numpy's "invalid value" RuntimeWarning, which reached users as a warning about their file).
        # Every step that can meet those samples runs under errstate, so reading a file never emits a RuntimeWarning.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            cop = np.column_stack([-m[:, 1] / f[:, 2], m[:, 0] / f[:, 2], np.zeros(len(f))])
            cop[f[:, 2] == 0.0, :2] = np.nan
            tz = m - np.cross(f, -cop)
            cop_W, tz_W = cop @ R.T + cor.mean(axis=0), tz @ R.T
        out.append({"unit_force": unit_force, "unit_moment": unit_force + unit_position, "unit_position": unit_position,
                    "cal_matrix": C, "corners": cor.T.copy(), "origin": origin, "force": (f @ R.T).T.copy(), "moment": (m @ R.T).T.copy(),
                    "center_of_pressure": cop_W.T.copy(), "Tz": tz_W.T.copy()})
    return out


def _extract(path: str) -> dict:
    import ezc3d
    import numpy as np

    plate_error = None
    c = ezc3d.c3d(path)  # raises if the file itself cannot be read
    fast = _platforms_type_2_3_4(c)
    if fast is None and "FORCE_PLATFORM" in c["parameters"]:
        try:
            c = ezc3d.c3d(path, extract_forceplat_data=True)
        except Exception as e:  # noqa: BLE001 - the markers are read without plates, the reason kept
            plate_error = f"{type(e).__name__}: {e}"
    h = c["header"]
    d = c["data"]
    res = {
        "header": {
            "first_frame": int(h["points"]["first_frame"]),
            "last_frame": int(h["points"]["last_frame"]),
            "point_rate": float(h["points"]["frame_rate"]),
            "analog_rate": float(h["analogs"]["frame_rate"]) if h.get("analogs") else 0.0,
        },
        "parameters": _params(c),
        "points": np.asarray(d["points"][:3], dtype=float),
        "residuals": np.asarray(d["meta_points"]["residuals"], dtype=float),
        "n_analog_frames": int(d["analogs"].shape[2]) if d["analogs"].ndim == 3 else 0,
        "plate_error": plate_error,
        "platforms": [],
        "layout_note": None,
    }
    relaid = _points_in_header_layout(path, c)
    if relaid is not None:
        res["points"], res["residuals"], res["layout_note"] = relaid
        res["n_analog_frames"] = 0
    platforms = fast if fast is not None else d.get("platform", [])
    for i, pf in enumerate(platforms if plate_error is None and relaid is None else []):
        res["platforms"].append({
            k: (np.asarray(pf[k]) if not isinstance(pf[k], str) else pf[k])
            for k in ("unit_force", "unit_moment", "unit_position", "cal_matrix", "corners", "origin",
                      "force", "moment", "center_of_pressure", "Tz")
        })
        res["platforms"][-1].update(_plate_channels(c, i))
    return res


def _plate_channels(c, i: int) -> dict:
    """Plate ``i``'s own analog channels as stored (``channels`` (N, k), ``channel_labels``; FORCE_PLATFORM:CHANNEL,
    6 per plate, 8 for type 3): for the reader's check of dead and saturated channels.  Empty when the parameters do
    not name them."""
    import numpy as np

    try:
        fp = c["parameters"]["FORCE_PLATFORM"]
        channels = np.asarray(fp["CHANNEL"]["value"]).astype(int)
        ptype = int(np.asarray(fp["TYPE"]["value"]).ravel()[i])
        analogs = np.asarray(c["data"]["analogs"], dtype=float)
        labels = list(c["parameters"].get("ANALOG", {}).get("LABELS", {}).get("value", []))
        ch = channels[:_n_channels(ptype), i] - 1
        if channels.ndim != 2 or analogs.ndim != 3 or ch.min() < 0 or ch.max() >= analogs.shape[1]:
            return {}
    except (KeyError, IndexError, TypeError, ValueError, AttributeError):
        return {}
    return {"channels": analogs[0, ch].T.copy(),
            "channel_labels": [str(labels[k]).strip() if k < len(labels) else f"channel {k + 1}" for k in ch]}


def _read_to(path: str, out: str) -> None:
    """Read ``path`` and pickle ``{"ok": raw}`` or ``{"error": kind, "message": text}`` to ``out`` (atomically)."""
    try:
        result = {"ok": _extract(path)}
    except MemoryError:
        result = {"error": "MemoryError", "message": "out of memory"}
    except Exception as e:  # noqa: BLE001 - every failure is reported to the parent
        result = {"error": type(e).__name__, "message": str(e)}
    tmp = out + ".part"
    with open(tmp, "wb") as f:
        pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, out)


def serve(stdin, stdout, workdir: str | None = None) -> int:
    """Read one file per request until ``stdin`` closes: each line is ``[FILE, OUT.pickle, MEM_LIMIT_BYTES]`` (JSON),
    answered by ``done`` on ``stdout`` once OUT is written (:func:`gaitopt._c3d_spawn.read_served`).

    ``workdir``: the requester's folder for OUT files (a ``gaitopt_c3d_*`` temporary folder), removed when ``stdin``
    closes, so that a requester killed without its own clean-up (SIGKILL, out of memory, Ctrl-C: SIGINT is ignored
    here) leaves no folder behind."""
    import json
    import signal

    # Ctrl-C reaches the whole process group: this child ends when its requester does (stdin closes), after removing
    # the folder, not half-way through that clean-up
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import ezc3d  # noqa: F401  (imported once: what a child per file pays every time)
    import numpy  # noqa: F401

    for line in stdin:
        if not line.strip():
            continue
        path, out, limit = json.loads(line)
        _limit_memory(int(limit), soft_only=True)
        _read_to(path, out)
        stdout.write("done\n")
        stdout.flush()
    if workdir and os.path.basename(os.path.normpath(workdir)).startswith("gaitopt_c3d_"):
        import shutil

        shutil.rmtree(workdir, ignore_errors=True)
    return 0


def main(argv: list[str]) -> int:
    if len(argv) > 1 and argv[1] == "--serve":
        return serve(sys.stdin, sys.stdout, argv[2] if len(argv) > 2 else None)
    path, out = argv[1], argv[2]
    _limit_memory(int(argv[3]) if len(argv) > 3 else 0)
    _read_to(path, out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
