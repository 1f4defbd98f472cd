"""Solve time of the dynamically consistent reconstruction, this tree against a git revision, alternated in one run.

For each trial and load mode the trial is read, :func:`gaitopt.pipeline.run` gives its calibration, kinematics and
GRF (untimed), and :func:`gaitopt.reconstruct.reconstruct` is timed (wall clock): ``split`` without plates (the
split's per-foot loads as known loads, the default without plates), ``plates`` with the measured plates.  Each side
runs in a fresh process with its own source on ``PYTHONPATH`` (the revision from ``git archive``); the sides alternate
within every round (the machine's speed drifts by tens of percent between minutes), and the best time of the rounds
is kept.  The two sides' coordinates and loads are compared (bit-identical, or their largest difference relative
to the column's largest magnitude).

Default trials: the shared C3D walks Vicon_analysis, gait-pig and PiG_Motion3_FF, each without and with plates.

Usage: ``python studies/consistent_timing.py --out DIR [--compare-rev REV] [--rounds 2] [--trials FILE:MODE ...]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import atomic_text, md_table, revision_source, shared_root  # noqa: E402

TRIALS = [f"c3d/walking/{f}.c3d:{m}" for f in ("Vicon_analysis", "gait-pig", "PiG_Motion3_FF") for m in ("split", "plates")]

TIMER = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
import numpy as np
import gaitopt
from gaitopt.io import read_trial
from gaitopt.pipeline import run
from gaitopt.reconstruct import reconstruct
path, mode, dump = sys.argv[1:4]
tr = read_trial(path)
r = run(tr, grf="both" if mode == "plates" else "estimated", progress=False)
t = time.perf_counter()
rec = reconstruct(r.model, tr, r.kinematics, measured=r.grf_measured if mode == "plates" else None,
                  estimated=None if mode == "plates" else r.grf_estimated)
wall = time.perf_counter() - t
np.savez(dump, q=rec.kinematics.q, f=rec.loads.f_W, p=np.nan_to_num(rec.loads.p_WCp))
print("JSON" + json.dumps({"solve_s": wall, "iterations": rec.info["iterations"], "gaitopt": gaitopt.__file__}))
"""


def _difference(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the column's largest magnitude (0 when bit-identical)."""
    a, b = a.reshape(len(a), -1), b.reshape(len(b), -1)
    scale = np.maximum(np.max(np.abs(a), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale)) if a.size else 0.0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--compare-rev", default=None, help="git revision timed against this tree (e.g. the commit before a change)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--trials", nargs="*", default=TRIALS, help="FILE:MODE, FILE relative to the shared data, MODE split|plates")
    a = ap.parse_args(argv)
    data, out = shared_root(), a.out
    out.mkdir(parents=True, exist_ok=True)
    repo = Path(__file__).resolve().parents[1]
    sides = {"this": str(repo)}
    if a.compare_rev:
        sides = {"base": str(revision_source(a.compare_rev, out / f"src_{a.compare_rev}")), "this": str(repo)}
    script = out / "_timer.py"
    script.write_text(TIMER)
    best: dict = {}
    for r in range(a.rounds):
        for spec in a.trials:
            rel, mode = spec.rsplit(":", 1)
            for side, path in sides.items():
                dump = out / f"{side}_{Path(rel).stem}_{mode}.npz"
                p = subprocess.run([sys.executable, str(script), str(data / rel), mode, str(dump)], capture_output=True, text=True,
                                   env={**os.environ, "PYTHONPATH": path})
                line = [x for x in p.stdout.splitlines() if x.startswith("JSON")]
                if p.returncode != 0 or not line:
                    raise SystemExit(f"{side} {spec} failed:\n{p.stderr[-2000:]}")
                res = json.loads(line[-1][4:])
                if Path(res["gaitopt"]).resolve().parent != (Path(path) / "gaitopt").resolve():
                    raise SystemExit(f"{side} imported gaitopt from {res['gaitopt']}, not {path}")
                b = best.setdefault(spec, {}).setdefault(side, res)
                if res["solve_s"] < b["solve_s"]:
                    best[spec][side] = res
                print(f"  round {r + 1} {side} {spec}: {res['solve_s']:.2f} s, {res['iterations']} iterations", flush=True)
    rows = []
    for spec in a.trials:
        rel, mode = spec.rsplit(":", 1)
        t = best[spec]["this"]
        row = [Path(rel).stem, mode, t["iterations"], f"{t['solve_s']:.2f}"]
        if "base" in best[spec]:
            bse = best[spec]["base"]
            za, zb = np.load(out / f"base_{Path(rel).stem}_{mode}.npz"), np.load(out / f"this_{Path(rel).stem}_{mode}.npz")
            same = all(np.array_equal(za[k], zb[k]) for k in ("q", "f", "p"))
            diff = max(_difference(za[k], zb[k]) for k in ("q", "f", "p"))
            row = [Path(rel).stem, mode, f"{bse['iterations']} / {t['iterations']}", f"{bse['solve_s']:.2f} → {t['solve_s']:.2f}",
                   f"{t['solve_s'] / bse['solve_s']:.2f}", "bit-identical" if same else f"{diff:.1e}"]
        rows.append(row)
    header = (["trial", "loads", "iterations", "solve s"] if not a.compare_rev else
              ["trial", "loads", f"iterations ({a.compare_rev} / this)", f"solve s ({a.compare_rev} → this)", "ratio", "q, loads"])
    md = (f"# Consistent reconstruction: solve time (best of {a.rounds} alternated rounds)\n\n" + md_table(header, rows)
          + f"\n\nload average at the end: {os.getloadavg()}\n")
    atomic_text(out / "consistent_timing.md", md)
    (out / "consistent_timing.json").write_text(json.dumps(best, indent=1))
    print(md)


if __name__ == "__main__":
    main()
