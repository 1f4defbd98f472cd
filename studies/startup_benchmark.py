"""Benchmark: what a user waits for -- whole ``gaitopt`` processes against baselines measured in the same run.

Method
------
Three comparisons, each between two whole processes started by this script back to back (the two
sides alternate, ``--repeats`` times, and the median wall time of each side is used), so both see the
same machine and load:

1. ``gaitopt ik --setup subject01_Setup_IK.xml --out TMP`` against OpenSim 4.6's IK tool on the same
   setup, also as a whole process (``$GAITOPT_OPENSIM_PYTHON``: start Python, ``import opensim``, load
   the model, ``InverseKinematicsTool.run()``, write its files; its logger at warnings only).
   Ratio: OpenSim wall / gaitopt wall (target >= 3).
2. ``gaitopt inspect pc_real.c3d`` against a bare Python process of the same interpreter that imports
   ezc3d and reads the same file (``ezc3d.c3d(path)``). Ratio: gaitopt wall / bare wall (target <= 2).
3. ``gaitopt run PiG_Motion3_FF.c3d --quiet --out TMP`` against its own pipeline compute (the
   ``timings_s.total`` it writes in ``summary.json``: model, IK, GRF, ID) plus 1.5 s.
   Ratio: wall / (compute + 1.5 s) (target <= 1.3). The difference is start-up (imports) and writing
   the outputs (files, figures, report, replay).

gaitopt's processes run with byte-code caching on (``PYTHONDONTWRITEBYTECODE`` removed, the cache in
a temporary ``PYTHONPYCACHEPREFIX``, filled by one untimed warm-up run of each command), as on an
installed copy; OpenSim's and ezc3d's packages carry their installed byte code. Each output goes to
a fresh temporary folder.

Run: ``python studies/startup_benchmark.py --out DIR [--repeats N]``; writes ``DIR/startup_benchmark.json``
and ``DIR/startup_benchmark.md`` and prints the three ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import atomic_text, opensim_python  # noqa: E402

from gaitopt.datasets import shared_data_dir  # noqa: E402

OSIM_IK = r"""
import sys
import opensim as osim
setup, model_path, trc, out_dir, mot_name = sys.argv[1:6]
try:
    osim.Logger.setLevelString("warn")
except Exception:
    pass
tool = osim.InverseKinematicsTool(setup)
model = osim.Model(model_path)  # kept alive: the tool does not own it
tool.setModel(model)
tool.setMarkerDataFileName(trc)
tool.setResultsDir(out_dir)
tool.setOutputMotionFileName(out_dir + "/" + mot_name)
sys.exit(0 if tool.run() else 1)
"""

BARE_EZC3D = "import sys, ezc3d; ezc3d.c3d(sys.argv[1])"

TARGETS = {"ik_setup_speedup_vs_opensim": (">=", 3.0), "inspect_over_bare_ezc3d": ("<=", 2.0),
           "run_wall_over_compute_plus_1.5s": ("<=", 1.3)}


def _timed(cmd, env=None, cwd=None) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return wall


def _gaitopt_env(cache: Path) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def main(argv=None) -> int:
    """Run the three comparisons; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each side (default 3; median used)")
    args = ap.parse_args(argv)
    data = shared_data_dir()
    if data is None:
        ap.error("shared data not found: set GAITOPT_SHARED_DATA")
    subj = data / "opensim" / "gait2392_subject01"
    setup = subj / "subject01_Setup_IK.xml"
    c3d_small = data / "c3d" / "walking" / "pc_real.c3d"
    c3d_run = data / "c3d" / "walking" / "PiG_Motion3_FF.c3d"
    osim_py = opensim_python()
    if osim_py is None:
        ap.error("OpenSim's Python not found or cannot import opensim: set GAITOPT_OPENSIM_PYTHON")
    gaitopt = [sys.executable, "-m", "gaitopt"]
    res = {"repeats": args.repeats, "python": sys.version.split()[0], "load_average_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="gaitopt_startup_") as td:
        td = Path(td)
        env = _gaitopt_env(td / "pycache")
        k = iter(range(10**6))

        def fresh() -> Path:
            p = td / f"out{next(k)}"
            return p

        # warm-up (fills the byte-code cache; untimed)
        _timed(gaitopt + ["ik", "--setup", str(setup), "--out", str(fresh())], env=env)
        _timed(gaitopt + ["inspect", str(c3d_small)], env=env)
        _timed(gaitopt + ["--help"], env=env)

        ik_g, ik_o, ins_g, ins_b, helps = [], [], [], [], []
        for _ in range(args.repeats):
            ik_g.append(_timed(gaitopt + ["ik", "--setup", str(setup), "--out", str(fresh())], env=env))
            o = fresh()
            o.mkdir()
            ik_o.append(_timed([osim_py, "-c", OSIM_IK, str(setup), str(subj / "subject01_simbody.osim"),
                                str(subj / "subject01_walk1.trc"), str(o), "subject01_walk1_ik.mot"], cwd=o))
            ins_g.append(_timed(gaitopt + ["inspect", str(c3d_small)], env=env))
            ins_b.append(_timed([sys.executable, "-c", BARE_EZC3D, str(c3d_small)]))
            helps.append(_timed(gaitopt + ["--help"], env=env))
        runs = []
        _timed(gaitopt + ["run", str(c3d_run), "--quiet", "--out", str(fresh())], env=env)  # warm-up
        for _ in range(args.repeats):
            o = fresh()
            wall = _timed(gaitopt + ["run", str(c3d_run), "--quiet", "--out", str(o)], env=env)
            compute = float(json.loads((o / "summary.json").read_text())["timings_s"]["total"])
            runs.append((wall, compute))
    med = statistics.median
    run_wall, run_compute = med(w for w, _ in runs), med(c for _, c in runs)
    res.update({
        "gaitopt_help_s": med(helps),
        "ik_setup": {"gaitopt_s": med(ik_g), "opensim_s": med(ik_o), "all_gaitopt_s": ik_g, "all_opensim_s": ik_o},
        "inspect": {"gaitopt_s": med(ins_g), "bare_ezc3d_s": med(ins_b), "all_gaitopt_s": ins_g, "all_bare_s": ins_b},
        "run": {"trial": c3d_run.name, "wall_s": run_wall, "pipeline_compute_s": run_compute, "all": runs},
        "load_average_end": os.getloadavg(),
    })
    ratios = {"ik_setup_speedup_vs_opensim": med(ik_o) / med(ik_g),
              "inspect_over_bare_ezc3d": med(ins_g) / med(ins_b),
              "run_wall_over_compute_plus_1.5s": run_wall / (run_compute + 1.5)}
    res["ratios"] = ratios
    res["targets_met"] = {k: (v >= TARGETS[k][1] if TARGETS[k][0] == ">=" else v <= TARGETS[k][1]) for k, v in ratios.items()}
    lines = ["# Start-up and output-writing benchmark", "",
             f"median of {args.repeats} alternating runs; load average {res['load_average_start'][0]:.1f} at start, "
             f"{res['load_average_end'][0]:.1f} at end", "",
             "| comparison | gaitopt | baseline | ratio | target | met |", "|---|---|---|---|---|---|",
             f"| `ik --setup` subject01 vs OpenSim IK tool (whole processes) | {med(ik_g):.2f} s | {med(ik_o):.2f} s | "
             f"{ratios['ik_setup_speedup_vs_opensim']:.2f}x faster | >= 3 | {res['targets_met']['ik_setup_speedup_vs_opensim']} |",
             f"| `inspect` pc_real.c3d vs bare ezc3d read | {med(ins_g):.2f} s | {med(ins_b):.2f} s | "
             f"{ratios['inspect_over_bare_ezc3d']:.2f} | <= 2 | {res['targets_met']['inspect_over_bare_ezc3d']} |",
             f"| `run` {c3d_run.name} wall vs pipeline compute + 1.5 s | {run_wall:.2f} s | {run_compute:.2f} + 1.5 s | "
             f"{ratios['run_wall_over_compute_plus_1.5s']:.2f} | <= 1.3 | {res['targets_met']['run_wall_over_compute_plus_1.5s']} |",
             "", f"`gaitopt --help`: {med(helps):.2f} s"]
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_text(args.out / "startup_benchmark.json", json.dumps(res, indent=2) + "\n")
    atomic_text(args.out / "startup_benchmark.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
