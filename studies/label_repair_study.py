"""Labelling errors the readers repair: two markers' labels exchanged, a piece of a trajectory that is another marker's.

Usage::

    python studies/label_repair_study.py --out DIR [--cases 100] [--seed 1]

Method
------
Every readable C3D/TRC file of the shared data is read with the repairs off (``fix_swaps=False, drop_misplaced=False``).

1. *No false repairs*: :func:`gaitopt.io._markers.find_label_swaps` and :func:`find_misplaced_pieces` on each file as
   it is (a piece found there is listed: it may be a real labelling error of the file).
2. *Swaps* (four trials: walking TRC, running TRC, two Vicon C3D): ``--cases`` random pairs of markers exchanged for
   1-40 frames at a random frame, as the file is and with 2 mm white noise added; per trial, the share undone exactly,
   missed (left as given), and made worse than the file (more frames wrong than injected).
3. *Misplaced pieces* (every file of 30 frames or more): 20 random cases of a marker's piece of 5-30 frames, between
   3-frame gaps, replaced by another marker's path more than 8 cm away; the share found (every frame of the piece where
   it has data inside a piece found: the source marker's own gaps split it).
4. *What they cost the fit*: the shipped model through :func:`gaitopt.pipeline.run` (``grf="estimated"``) on three
   C3D trials and on ``subject01_walk1.trc`` with its model: the largest joint-angle change from the clean trial with
   a 10-frame heel/toe swap (TRC) or a 25-frame toe piece that is another foot marker's (C3D), without the repair and
   with it (the repaired trial, for a piece, has those frames missing).

Writes ``DIR/label_repair.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import atomic_text, md_table, shared_root  # noqa: E402

SWAP_TRIALS = ("opensim/gait2392_subject01/subject01_walk1.trc", "opensim/rajagopal_running/ExpData/motion_capture_run.trc",
               "c3d/walking/Vicon_analysis.c3d", "c3d/walking/walking2.c3d")
PIECE_TRIALS = ("c3d/walking/Vicon_analysis.c3d", "c3d/walking/PiG_Motion3_FF.c3d", "c3d/walking/walking2.c3d")


def _read(path):
    from gaitopt.io import read_trial

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_trial(path, fix_swaps=False, drop_misplaced=False)


def _files(root: Path):
    pats = ("*.c3d", "*.C3D", "*.trc")
    return sorted({p for pat in pats for p in root.rglob(pat)})


def swap_sweep(p, cases, rng):
    from gaitopt.io._markers import find_label_swaps

    T, M, _ = p.shape
    out = {}
    for sd in (0.0, 0.002):
        q0 = p + rng.normal(0.0, sd, p.shape)
        exact = missed = worse = 0
        for _ in range(cases):
            a, b = rng.choice(M, 2, replace=False)
            s = int(rng.integers(2, T - 3))
            L = int(rng.integers(1, min(40, T - s)))
            q = q0.copy()
            q[s:s + L, [a, b]] = q[s:s + L, [b, a]]
            perm, _ = find_label_swaps(q)
            fixed = np.take_along_axis(q, perm[:, :, None], axis=1)
            wrong = int((~np.isclose(np.nan_to_num(fixed), np.nan_to_num(q0)).all(axis=(1, 2))).sum())
            exact += wrong == 0
            missed += wrong == L
            worse += wrong > L
        out[f"noise_{int(sd * 1000)}mm"] = {"cases": cases, "exact": exact, "missed": missed, "worse": worse}
    return out


def piece_sweep(p, rng, n=20):
    from gaitopt.io._markers import find_misplaced_pieces

    T, M, _ = p.shape
    found = tried = 0
    for _ in range(n):
        a, b = rng.choice(M, 2, replace=False)
        s = int(rng.integers(5, T - 40))
        L = int(rng.integers(5, 30))
        q = p.copy()
        q[s - 3:s, a] = np.nan
        q[s + L:s + L + 3, a] = np.nan
        q[s:s + L, a] = q[s:s + L, b]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            d = np.nanmedian(np.linalg.norm(p[s:s + L, a] - p[s:s + L, b], axis=1)) if np.isfinite(q[s:s + L, a]).any() else np.nan
        if not d > 0.08:
            continue
        tried += 1
        hit = np.zeros(T, bool)
        for m, s0, t0, *_ in find_misplaced_pieces(q):
            if m == a:
                hit[s0:t0] = True
        inj = np.zeros(T, bool)
        inj[s:s + L] = np.isfinite(q[s:s + L, a]).all(axis=1)  # the source's own gaps split the piece
        found += bool(hit[inj].all())
    return {"cases": tried, "found": found}


def fit_cost(path, kind, model=None):
    """Largest joint-angle change (deg) from the clean trial, without and with the repair."""
    import gaitopt.pipeline as P
    from gaitopt.io._markers import drop_misplaced_pieces, find_label_swaps

    tr = _read(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clean = P.run(tr, model=model, grf="estimated", progress=False).kinematics
    names, mk = list(tr.marker_names), list(clean.marker_names)
    z = np.nanmedian(tr.p_WM[:, [names.index(n) for n in mk], 2], axis=0)
    low = [names.index(mk[i]) for i in np.argsort(z)]
    i0 = int(np.argmin(np.abs(tr.times - clean.times[0])))
    s = i0 + clean.n_frames // 3
    p = tr.p_WM.copy()
    if kind == "swap":
        a, b, L = low[0], low[2], 10
        p[s:s + L, [a, b]] = p[s:s + L, [b, a]]
        perm, _ = find_label_swaps(p)
        repaired = np.take_along_axis(p, perm[:, :, None], axis=1)
    else:
        a, b, L = low[0], low[2], 25
        p[s - 4:s, a] = np.nan
        p[s + L:s + L + 4, a] = np.nan
        p[s:s + L, a] = p[s:s + L, b]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            repaired, _ = drop_misplaced_pieces(names, p, tr.times, path)
    rows = {}
    for tag, arr in (("without", p), ("with", repaired)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            k = P.run(dataclasses.replace(tr, p_WM=arr), model=model, grf="estimated", progress=False).kinematics
        rot = [i for i, n in enumerate(k.coordinate_names) if not n.startswith("pelvis_t")]
        d = np.degrees(np.abs(k.q[:, rot] - clean.q[:, rot])).max(axis=0)
        rows[tag] = {"max_change_deg": float(d.max()), "coordinate": k.coordinate_names[rot[int(np.argmax(d))]]}
    return {"kind": kind, "markers": f"{names[a]} <- {names[b]}", "frames": L, **rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    from gaitopt.io._markers import find_label_swaps, find_misplaced_pieces

    root = shared_root()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    res = {"as_is": {}, "swaps": {}, "pieces": {}, "fit": []}
    for f in _files(root):
        rel = str(f.relative_to(root))
        try:
            tr = _read(f)
        except Exception as e:  # the shared data holds unreadable files on purpose
            res["as_is"][rel] = {"error": type(e).__name__}
            continue
        p = tr.p_WM
        res["as_is"][rel] = {"swaps": [(tr.marker_names[a], tr.marker_names[b], int(fr.sum())) for a, b, fr in find_label_swaps(p)[1]],
                             "pieces": [(tr.marker_names[a], int(s), int(t), round(1000 * d)) for a, s, t, d, _ in find_misplaced_pieces(p)]}
        if len(p) >= 45:
            res["pieces"][rel] = piece_sweep(p, rng)
        if rel in SWAP_TRIALS:
            res["swaps"][rel] = swap_sweep(p, args.cases, rng)
        print(rel, res["as_is"][rel], res["pieces"].get(rel), res["swaps"].get(rel), flush=True)
    s01 = root / "opensim/gait2392_subject01"
    res["fit"].append({"trial": "subject01_walk1.trc", **fit_cost(s01 / "subject01_walk1.trc", "swap", model=str(s01 / "subject01_simbody.osim"))})
    for rel in PIECE_TRIALS:
        res["fit"].append({"trial": Path(rel).name, **fit_cost(root / rel, "piece")})
        print(res["fit"][-1], flush=True)
    lines = ["# Labelling errors the readers repair", "", "## Files as they are", ""]
    lines.append(md_table(["file", "swaps found", "pieces found (marker, frames, mm off)"],
                          [[k, v.get("error") or str(v["swaps"] or "-"), "" if "error" in v else str(v["pieces"] or "-")] for k, v in res["as_is"].items()]))
    lines += ["", "## Injected swaps (exact / missed / worse than the file, of cases)", ""]
    lines.append(md_table(["trial", "as recorded", "+2 mm noise"],
                          [[k, *(f"{d['exact']} / {d['missed']} / {d['worse']} of {d['cases']}" for d in v.values())] for k, v in res["swaps"].items()]))
    lines += ["", "## Injected misplaced pieces (found of cases)", ""]
    lines.append(md_table(["file", "found"], [[k, f"{v['found']} of {v['cases']}"] for k, v in res["pieces"].items()]))
    lines += ["", "## Largest joint-angle change from the clean trial (deg)", ""]
    lines.append(md_table(["trial", "error", "without repair", "with repair"],
                          [[r["trial"], f"{r['kind']} {r['markers']}, {r['frames']} frames", f"{r['without']['max_change_deg']:.1f} ({r['without']['coordinate']})",
                            f"{r['with']['max_change_deg']:.2f} ({r['with']['coordinate']})"] for r in res["fit"]]))
    text = "\n".join(lines) + "\n"
    atomic_text(out / "label_repair.md", text)
    atomic_text(out / "label_repair.json", json.dumps(res, indent=1))
    print(text)


if __name__ == "__main__":
    main()
