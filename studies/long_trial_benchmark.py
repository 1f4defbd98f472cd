"""Cost of long trials: wall time and peak memory of the pipeline against the number of frames.

Usage::

    python studies/long_trial_benchmark.py --out DIR [--durations 6 24 120] [--consistent-durations 6 24]

Method. Synthetic walking trials (:func:`gaitopt.synthetic.make_walking_trial`, 100 Hz, plates) of each duration are
made once and saved (``DIR/trial_<s>s.npz``, untimed: the generator balances every frame and is slow); each is then
run in a fresh process through :func:`gaitopt.pipeline.run` (``grf="both"``, as ``gaitopt run`` without writing files)
and, for the ``--consistent-durations``, with ``consistent=True``; the process's wall time for the run and its peak
resident memory (``ru_maxrss``, the whole process: Python, Drake and the trial included) are recorded.  Reported per
duration: seconds, ms per frame and MB of peak memory per frame above the shortest trial's, so that a cost linear in
frames shows as a constant ms per frame (ratios within one run; the machine's speed drifts between minutes).

Writes ``DIR/long_trials.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import atomic_text, md_table  # noqa: E402

CHILD = r"""
import json, pickle, resource, sys, time, warnings
import gaitopt.pipeline as P
path, consistent = sys.argv[1], sys.argv[2] == "1"
trial = pickle.load(open(path, "rb"))
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    r = P.run(trial, grf="both", progress=False, consistent=consistent)
wall = time.perf_counter() - t0
print(json.dumps({"frames": len(trial.times), "wall_s": wall, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_before_run_mb": rss0}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--durations", type=float, nargs="+", default=[6.0, 24.0, 120.0])
    ap.add_argument("--consistent-durations", type=float, nargs="*", default=[6.0, 24.0])
    args = ap.parse_args(argv)
    import pickle

    from gaitopt.synthetic import make_walking_trial

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    durations = sorted(set(args.durations) | set(args.consistent_durations))
    files = {}
    for d in durations:
        f = out / f"trial_{d:g}s.pkl"
        if not f.exists():
            print(f"making a {d:g} s synthetic trial ...", flush=True)
            f.write_bytes(pickle.dumps(make_walking_trial(duration_s=d).trial))
        files[d] = f
    res = {"default": [], "consistent": []}
    for mode, ds in (("default", args.durations), ("consistent", args.consistent_durations)):
        for d in sorted(ds):
            p = subprocess.run([sys.executable, "-c", CHILD, str(files[d]), "1" if mode == "consistent" else "0"],
                               capture_output=True, text=True, check=False)
            if p.returncode != 0:
                res[mode].append({"duration_s": d, "error": (p.stderr.strip().splitlines() or ["?"])[-1]})
                print(mode, d, res[mode][-1], flush=True)
                continue
            row = json.loads(p.stdout.strip().splitlines()[-1])
            row["duration_s"] = d
            res[mode].append(row)
            print(mode, row, flush=True)
    lines = ["# Long trials: pipeline cost against frames (100 Hz synthetic walking, plates)", ""]
    for mode, rows in res.items():
        ok = [r for r in rows if "error" not in r]
        if not ok:
            continue
        base = ok[0]
        table = []
        for r in rows:
            if "error" in r:
                table.append([f"{r['duration_s']:g}", "-", "-", "-", "-", r["error"]])
                continue
            slope = (r["peak_mb"] - base["peak_mb"]) / (r["frames"] - base["frames"]) if r["frames"] > base["frames"] else float("nan")
            table.append([f"{r['duration_s']:g}", str(r["frames"]), f"{r['wall_s']:.1f}", f"{1000 * r['wall_s'] / r['frames']:.2f}",
                          f"{r['peak_mb']:.0f}", "" if slope != slope else f"{slope:.3f}"])
        lines += [f"## `pipeline.run(grf='both'{', consistent=True' if mode == 'consistent' else ''})`", "",
                  md_table(["s", "frames", "wall s", "ms / frame", "peak MB", "MB / frame above the shortest"], table), ""]
    text = "\n".join(lines)
    atomic_text(out / "long_trials.md", text)
    atomic_text(out / "long_trials.json", json.dumps(res, indent=1))
    print(text)


if __name__ == "__main__":
    main()
