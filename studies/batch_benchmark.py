"""Batch benchmark: a study of 8 trials with ``gaitopt batch`` against 8 separate ``gaitopt run`` calls,
against itself on 1 and 2 workers and resumed, and against OpenSim's IK + ID tools.

Method. The study is built in ``--out DIR/study`` from symbolic links to the shared data (nothing is
copied): four subjects, each with one distinct dynamic trial linked twice under two names (the
shared data has fewer than 8 distinct trials the shipped model fits; a re-run of the same file
costs the same as a new one), so 8 trials:

- ``s01``: ``subject01_walk1.trc`` (TRC, gait2392 markers, its ``_grf.mot`` plates) with the static
  ``subject01_static.trc``;
- ``pig``: ``PiG_Motion3_FF.c3d`` with the static ``PiG_Calibration-FlatFoot-One.c3d``;
- ``vicon``: ``Vicon_analysis.c3d``; ``gaitpig``: ``gait-pig.c3d`` (no static trial, no mass in the
  file: each trial calibrates on itself and takes its mass from the plates, as ``gaitopt run``).

Every command runs as a subprocess of this script, one after another in the same run, with gaitopt's byte code
cached as an installed copy has it (:func:`installed_env`), and is timed from process start to exit (wall clock): (1) ``gaitopt run`` once per trial with the subject's
``--static`` and ``--forces``; (2) ``gaitopt batch --workers 1``; (3) ``gaitopt batch --workers 2``, (1), (2) and (3)
in turn ``--rounds`` times (default 3; medians and the median of each round's ratios reported: the machine's speed moves
by tens of percent between half-minutes);
(4) ``gaitopt batch --workers 1 --resume`` on (2)'s finished output. The outputs of (1), (2) and (3)
are compared file by file (largest relative difference over every number of every ``.mot``/``.sto``).
Peak memory per worker is the largest ``worker_max_rss_mb`` of ``batch.csv`` (the worker's
``ru_maxrss``); over a long batch (``--memory-trials N``, default 64: ``--workers 1`` on N links of the same files), the
growth of that peak per trial between the study's count and N, and the peak it projects at 1000 trials. Against OpenSim: 8 copies of ``subject01_walk1.trc`` with the OpenSim model
``subject01_simbody.osim`` and the IK task set ``subject01_Setup_IK.xml`` through ``gaitopt batch
--model … --ik-setup … --grf measured`` (IK, measured-GRF ID; with and without figures/replay) vs
OpenSim 4.6's ``InverseKinematicsTool`` then ``InverseDynamicsTool`` on the same setups, 8 times one
after another in one OpenSim process (``$GAITOPT_OPENSIM_PYTHON``), timed from process start; the gaitopt rows and
OpenSim in turn ``--rounds`` times, the median of each round's ratio reported (the study-sized count once).

Targets (issue 17): (2) ≤ 0.6 × (1); (3) ≤ 0.55 × (2); (4) ≤ 0.05 × (2); OpenSim ≥ 10 × gaitopt;
≤ 1.5 GB per worker. The machine is shared: the ratios hold only within one run.

With ``--compare-rev REV`` the per-trial compute of git revision ``REV`` (e.g. the commit before a speed-up) and of
this tree are timed alternately in the same run (:func:`compare_compute`): a before/after under the same machine load.

The fixed start-up of a batch (the interpreter, Drake and the model in each worker: about a second) weighs on 8
short trials (0.15 s each in a worker) as it does not on a study: ``--opensim-trials N`` (default 40) repeats the
``ik-id`` rows and OpenSim at N trials and reports the cost of one more trial (the slope between the two counts) next
to the ratios at both counts.

Usage: ``python studies/batch_benchmark.py --out DIR [--trials 8] [--opensim-trials 40] [--memory-trials 64] [--opensim-only] [--skip-opensim] [--compare-rev REV]``
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OPENSIM_PYTHON, atomic_text, md_table, opensim_python, revision_source, shared_root  # noqa: E402

GAITOPT = [sys.executable, "-m", "gaitopt"]
LIKE_OPENSIM = ["--ik", "frame", "--outputs", "ik-id", "--cutoff", "6"]
"""gaitopt doing what OpenSim's two tools do: per-frame IK, coordinates low-passed at 6 Hz (the
``lowpass_cutoff_frequency_for_coordinates`` of ``subject01_Setup_InverseDynamics.xml``, given, not chosen by residual
analysis) and differentiated as the ID tool does, measured-GRF ID; writing the IK, marker-error, GRF and ID files and
summary.json (no gait analysis, figures, report or replay, which OpenSim's tools do not make)."""
S01 = "opensim/gait2392_subject01"

SUBJECTS = {
    "s01": {"dynamic": f"{S01}/subject01_walk1.trc", "forces": f"{S01}/subject01_walk1_grf.mot", "static": f"{S01}/subject01_static.trc"},
    "pig": {"dynamic": "c3d/walking/PiG_Motion3_FF.c3d", "static": "c3d/walking/PiG_Calibration-FlatFoot-One.c3d"},
    "vicon": {"dynamic": "c3d/walking/Vicon_analysis.c3d"},
    "gaitpig": {"dynamic": "c3d/walking/gait-pig.c3d"},
}

OSIM_SCRIPT = r"""
import json, sys, time, os
t_start = time.perf_counter()
import opensim as osim
ik_setup, id_setup, model, trc, loads, out_root, n = sys.argv[1:8]
try:
    osim.Logger.setLevelString("warn")
except Exception:
    pass
t_import = time.perf_counter() - t_start
runs = []
for k in range(int(n)):
    out = os.path.join(out_root, f"trial{k}")
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    ik = osim.InverseKinematicsTool(ik_setup)
    mdl = osim.Model(model)  # kept referenced: the tool does not own it
    ik.setModel(mdl)
    ik.setMarkerDataFileName(trc)
    ik.setResultsDir(out)
    ik.setOutputMotionFileName(os.path.join(out, "ik.mot"))
    ok1 = ik.run()
    t1 = time.perf_counter()
    idt = osim.InverseDynamicsTool(id_setup)
    idt.setModelFileName(model)
    idt.setCoordinatesFileName(os.path.join(out, "ik.mot"))
    idt.setExternalLoadsFileName(loads)
    idt.setResultsDir(out)
    idt.setOutputGenForceFileName("id.sto")
    ok2 = idt.run()
    t2 = time.perf_counter()
    runs.append({"ok": bool(ok1 and ok2), "ik_s": t1 - t0, "id_s": t2 - t1})
print("JSON" + json.dumps({"import_s": t_import, "runs": runs}))
"""


TRIAL_TIMER = r"""
import json, os, sys, time, warnings
from dataclasses import asdict
warnings.simplefilter("ignore")
from gaitopt import batch as B
B._init_worker(1)
import gaitopt
jobs = json.load(open(sys.argv[1]))
out = {"gaitopt": os.path.dirname(gaitopt.__file__), "trials": {}, "calibration_s": {}}
payloads = {}
warm = False
for j in jobs:
    opts = B.RunOptions(**j["options"])
    spec = B.TrialSpec(**j["spec"])
    if opts.is_shipped() and opts.calibrate and spec.static and spec.subject not in payloads:
        t0 = time.perf_counter()
        payloads[spec.subject] = B._calibrate_subject({"subject": spec.subject, "first_trial": spec.path, "static": spec.static,
                                                       "options": j["options"]})
        out["calibration_s"][spec.subject] = time.perf_counter() - t0
    job = {"kind": "trial", "spec": j["spec"], "options": j["options"], "out_dir": j["out_dir"], "calibration": payloads.get(spec.subject)}
    if not warm:  # the first trial of a worker also pays lazy imports (scipy.signal, ...): not per-trial compute
        B._run_job(job)
        warm = True
    t0, c0 = time.perf_counter(), time.process_time()
    r = B._run_job(job)
    out["trials"][spec.subject + "/" + spec.name] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                                                     "status": r["status"], "marker_rms_m": r["row"].get("marker_rms_m")}
print("JSON" + json.dumps(out))
"""


OSIM_TAGS = ("w2", "w2_noplots", "w1_noplots", "w2_ik-id", "w1_ik-id")
OSIM_EXTRA = {"w2": ["--workers", "2"], "w2_noplots": ["--workers", "2", "--no-plots", "--no-replay"],
              "w1_noplots": ["--workers", "1", "--no-plots", "--no-replay"],
              "w2_ik-id": ["--workers", "2", *LIKE_OPENSIM], "w1_ik-id": ["--workers", "1", *LIKE_OPENSIM]}


def opensim_comparison(out: Path, data: Path, py: str, n: int, tags, env: dict, prefix: str, rounds: int = 1) -> dict:
    """``gaitopt batch`` rows ``tags`` and OpenSim's IK + ID tools on ``n`` copies of subject01_walk1, one after another,
    ``rounds`` times in turn: each ratio is OpenSim's time over gaitopt's within a round, and the median over the rounds
    is reported (both sides move by tens of percent between runs on a shared machine: OpenSim's 8 trials took 9.8 s
    in one run and 12.7 s in the next), with the medians of the times."""
    osim: dict = {"n_trials": n, "rounds": rounds}
    d = data / S01
    os_study = out / f"{prefix}_study"
    shutil.rmtree(os_study, ignore_errors=True)
    for k in range(n):
        link(d / "subject01_walk1.trc", os_study / "s01" / f"walk{k}.trc")
        link(d / "subject01_walk1_grf.mot", os_study / "s01" / f"walk{k}_grf.mot")
    common = [str(os_study), "--model", str(d / "subject01_simbody.osim"), "--ik-setup", str(d / "subject01_Setup_IK.xml"),
              "--grf", "measured", "--quiet"]
    script = out / "_opensim_ik_id.py"
    script.write_text(OSIM_SCRIPT)
    od = out / f"{prefix}_opensim"
    per: dict = {}
    for rnd in range(max(1, rounds)):
        for tag in tags:
            extra = OSIM_EXTRA[tag]
            dest = out / f"{prefix}_batch_{tag}"
            shutil.rmtree(dest, ignore_errors=True)
            w, p = timed([*GAITOPT, "batch", *common[:1], "--out", str(dest), *common[1:], *extra], env=env)
            rows = read_rows(dest / "batch.csv") if (dest / "batch.csv").exists() else []
            per.setdefault(f"gaitopt_{tag}_s", []).append(w)
            per.setdefault(f"gaitopt_{tag}_cpu_s", []).append(CPU["last"])
            osim[f"gaitopt_{tag}_ok"] = sum(r["status"] == "ok" for r in rows)
            if rows and rows[0]["status"] != "ok":
                osim[f"gaitopt_{tag}_error"] = rows[0]["error"]
            print(f"  round {rnd + 1}: gaitopt batch (OpenSim model, {n} trials) {' '.join(extra)}: {w:.1f} s, "
                  f"{osim[f'gaitopt_{tag}_ok']}/{n} ok", flush=True)
        shutil.rmtree(od, ignore_errors=True)
        w, p = timed([py, str(script), str(d / "subject01_Setup_IK.xml"), str(d / "subject01_Setup_InverseDynamics.xml"),
                      str(d / "subject01_simbody.osim"), str(d / "subject01_walk1.trc"), str(d / "subject01_walk1_grf.xml"), str(od),
                      str(n)], cwd=str(d))
        line = [s for s in p.stdout.splitlines() if s.startswith("JSON")]
        if p.returncode != 0 or not line:
            osim["error"] = (p.stderr or p.stdout)[-1000:]
            break
        r = json.loads(line[-1][4:])
        for key, v in (("opensim_s", w), ("opensim_cpu_s", CPU["last"]), ("opensim_import_s", r["import_s"]),
                       ("opensim_ik_s", sum(x["ik_s"] for x in r["runs"])), ("opensim_id_s", sum(x["id_s"] for x in r["runs"]))):
            per.setdefault(key, []).append(v)
        osim["opensim_ok"] = sum(x["ok"] for x in r["runs"])
        for tag in tags:
            per.setdefault(f"ratio_{tag}", []).append(w / per[f"gaitopt_{tag}_s"][-1])
        print(f"  round {rnd + 1}: OpenSim IK+ID x{n} in one process: {w:.1f} s (IK {per['opensim_ik_s'][-1]:.1f} s, "
              f"ID {per['opensim_id_s'][-1]:.1f} s)", flush=True)
    for key, v in per.items():
        osim[key] = float(np.median(v))
        osim[f"{key}_rounds"] = v
    return osim


def opensim_rows(osim: dict) -> list:
    """Table rows of one :func:`opensim_comparison`."""
    rows = []
    n = osim.get("n_trials")
    for tag in OSIM_TAGS:
        g = osim.get(f"gaitopt_{tag}_s")
        if g and f"ratio_{tag}" in osim:
            each = osim[f"ratio_{tag}_rounds"]
            rounds = f" (median of {len(each)} alternated rounds: " + ", ".join(f"{x:.2f}" for x in each) + ")" if len(each) > 1 else ""
            rows.append([f"OpenSim model, {n} trials: `gaitopt batch` {tag.replace('_', ' ')}", f"{g:.1f}", f"{osim[f'gaitopt_{tag}_cpu_s']:.1f}",
                         f"OpenSim IK+ID ({osim['opensim_s']:.1f} s, CPU {osim['opensim_cpu_s']:.1f} s) = {osim[f'ratio_{tag}']:.2f} × gaitopt"
                         + rounds, "≥ 10"])
    return rows


def compare_compute(out: Path, study: Path, os_study: Path | None, rev: str, rounds: int = 2) -> dict:
    """Per-trial compute of this tree and of git revision ``rev``, alternating in this run (same machine load).

    Each side runs in a fresh process with its own source on ``PYTHONPATH`` (``rev`` from ``git archive``):
    worker initialisation, one warm-up trial, then every trial timed warm (wall and CPU), as a batch worker
    runs them (subject calibrations timed apart). ``--ik frame --outputs ik-id`` on the OpenSim-model study
    ``rounds`` times per side (minimum kept); the default pipeline on the distinct trials of the study once.
    """
    from dataclasses import asdict

    from gaitopt.batch import RunOptions, discover_trials

    repo = Path(__file__).resolve().parents[1]
    src = revision_source(rev, out / f"src_{rev}")
    sides = {"base": str(src), "this": str(repo)}
    sets = {}
    if os_study is not None:
        d = shared_root() / S01
        o = RunOptions(model=str(d / "subject01_simbody.osim"), ik_setup=str(d / "subject01_Setup_IK.xml"), grf="measured",
                       ik="frame", outputs="ik-id", cutoff=6.0, plots=False, replay=False)
        sets["ik-id"] = ([asdict(x) for x in discover_trials([str(os_study)])], asdict(o), rounds)
    distinct = {}
    for x in discover_trials([str(study)]):
        distinct.setdefault(str(Path(x.path).resolve()), x)
    sets["default"] = ([asdict(x) for x in distinct.values()], asdict(RunOptions()), 1)
    res = {"rev": rev, "load_start": os.getloadavg()}
    for name, (specs, opts, n_rounds) in sets.items():
        jobs = [{"spec": sp, "options": opts, "out_dir": str(out / "compare" / name / sp["subject"] / sp["name"])} for sp in specs]
        jf = out / f"compare_{name}.json"
        jf.write_text(json.dumps(jobs))
        best: dict = {}
        for r in range(n_rounds):
            for side, path in sides.items():
                script = out / "_trial_timer.py"
                script.write_text(TRIAL_TIMER)
                env = {**os.environ, "PYTHONPATH": path}
                p = subprocess.run([sys.executable, str(script), str(jf)], capture_output=True, text=True, env=env)
                line = [x for x in p.stdout.splitlines() if x.startswith("JSON")]
                if p.returncode != 0 or not line:
                    raise SystemExit(f"compare ({side}, {name}) failed:\n{p.stderr[-2000:]}")
                rr = json.loads(line[-1][4:])
                if Path(rr["gaitopt"]).resolve() != (Path(path) / "gaitopt").resolve():
                    raise SystemExit(f"compare: {side} imported gaitopt from {rr['gaitopt']}, not {path}")
                for k, v in rr["trials"].items():
                    b = best.setdefault(side, {}).setdefault(k, v)
                    if v["cpu_s"] < b["cpu_s"]:
                        best[side][k] = v
                best.setdefault(side + "_calibration_s", rr["calibration_s"])
                print(f"  compare {name} {side} round {r + 1}: CPU {sum(v['cpu_s'] for v in rr['trials'].values()):.2f} s", flush=True)
        res[name] = best
    res["load_end"] = os.getloadavg()
    shutil.rmtree(src, ignore_errors=True)
    return res


def compare_table(cmp: dict) -> list:
    """Markdown lines of :func:`compare_compute`'s result."""
    lines = [f"## Per-trial compute, {cmp['rev']} vs this tree (alternating in one run; load average "
             f"{cmp['load_start'][0]:.1f} at the start, {cmp['load_end'][0]:.1f} at the end)", ""]
    for name in ("ik-id", "default"):
        if name not in cmp:
            continue
        b, t = cmp[name]["base"], cmp[name]["this"]
        rows = []
        for k in b:
            rb, rt = b[k], t.get(k, {})
            rows.append([k, f"{rb['cpu_s']:.2f}", f"{rt.get('cpu_s', float('nan')):.2f}", f"{rt.get('cpu_s', np.nan) / rb['cpu_s']:.2f}",
                         f"{1000 * float(rb['marker_rms_m'] or 'nan'):.4f}", f"{1000 * float(rt.get('marker_rms_m') or 'nan'):.4f}"])
        cb, ct = sum(v["cpu_s"] for v in b.values()), sum(v["cpu_s"] for v in t.values())
        wb, wt = sum(v["wall_s"] for v in b.values()), sum(v["wall_s"] for v in t.values())
        rows.append(["**total**", f"{cb:.2f}", f"{ct:.2f}", f"{ct / cb:.2f}", "", ""])
        lines += [f"`{name}` ({'8 OpenSim-model trials, --ik frame --outputs ik-id --cutoff 6' if name == 'ik-id' else 'default pipeline, distinct trials'}; "
                  f"warm per-trial wall {wb:.2f} -> {wt:.2f} s):", "",
                  md_table(["trial", "CPU s base", "CPU s this", "ratio", "marker RMS mm base", "marker RMS mm this"], rows), ""]
    return lines


def link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(src)


def build_study(root: Path, data: Path, n_trials: int) -> list:
    """Symlinked study: per subject its static trial and ``copies`` names for its dynamic trial."""
    if root.exists():
        shutil.rmtree(root)
    copies = max(1, -(-n_trials // len(SUBJECTS)))
    trials = []
    for subj, d in SUBJECTS.items():
        src = data / d["dynamic"]
        static = None
        if d.get("static"):
            s = data / d["static"]
            static = root / subj / ("static_" + s.name if "static" not in s.name.lower() and "cal" not in s.name.lower() else s.name)
            link(s, static)
        for k in range(copies):
            if len(trials) >= n_trials:
                break
            stem = src.stem if k == 0 else f"{src.stem}_copy{k}"
            dst = root / subj / f"{stem}{src.suffix}"
            link(src, dst)
            forces = None
            if d.get("forces"):
                forces = root / subj / f"{stem}_grf.mot"
                link(data / d["forces"], forces)
            trials.append({"subject": subj, "name": stem, "path": dst, "static": static, "forces": forces})
    return trials


CPU = {"last": 0.0}
LOAD0 = (0.0, 0.0, 0.0)


def installed_env() -> dict:
    """The environment of every timed command, gaitopt's as an installed copy runs: byte code cached.

    A ``pip install`` (not editable) writes gaitopt's byte code at install time, as OpenSim's, numpy's and Drake's
    packages carry theirs; where ``PYTHONDONTWRITEBYTECODE`` is set (this machine sets it) an editable checkout
    recompiles gaitopt's modules in every process (~0.15 s each, 0.1 s of a batch worker's start), which the
    benchmark would count against gaitopt alone.  So the variable is removed for the timed commands and gaitopt's
    byte code is compiled once, untimed, beside its sources (``__pycache__``, ignored by git).
    """
    import compileall

    env = {**os.environ}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    pkg = Path(__file__).resolve().parents[1] / "gaitopt"
    if not compileall.compile_dir(str(pkg), quiet=1):
        raise SystemExit(f"could not compile the byte code of {pkg}")
    return env


def timed(cmd, **kw) -> tuple:
    """Run ``cmd``; returns (wall s, CompletedProcess) and leaves its CPU time (user+sys of it and its
    children, s) in ``CPU["last"]``: the machine is shared, so CPU time is reported next to wall time."""
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU["last"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, p


def max_rel_diff(a: Path, b: Path) -> tuple:
    """Largest difference over every number of every .mot/.sto in folder a vs b, relative to the column's
    largest magnitude; and the number of files compared."""
    from gaitopt.io import read_storage

    worst, n = 0.0, 0
    for fa in sorted(a.glob("*.[ms][ot][to]")):
        fb = b / fa.name
        if not fb.exists():
            return float("inf"), n
        x, y = read_storage(fa).data, read_storage(fb).data
        if x.shape != y.shape:
            return float("inf"), n
        # relative to each column's largest magnitude (a pointwise ratio is meaningless where a moment crosses zero)
        scale = np.nanmax(np.maximum(np.abs(x), np.abs(y)), axis=0, initial=0.0)[None, :]
        ok = np.isfinite(x) & np.isfinite(y) & (scale > 1e-12)
        if ok.any():
            worst = max(worst, float(np.max(np.abs(x - y)[ok] / np.broadcast_to(scale, x.shape)[ok])))
        n += 1
    return worst, n


def memory_growth(out: Path, data: Path, env: dict, n_long: int, rows_short: list) -> dict:
    """``gaitopt batch --workers 1`` on ``n_long`` trials (the study's files linked under more names): the worker's peak
    memory (``ru_maxrss``, its largest ``worker_max_rss_mb``) there and on the study's ``--workers 1`` batch, and the growth
    per trial between the two counts, with the peak it projects for 1000 trials (a study's size)."""
    study = out / "memory_study"
    build_study(study, data, n_long)
    dest = out / "memory_batch"
    shutil.rmtree(dest, ignore_errors=True)
    w, p = timed([*GAITOPT, "batch", str(study), "--out", str(dest), "--quiet", "--workers", "1"], env=env)
    rows = read_rows(dest / "batch.csv") if (dest / "batch.csv").exists() else []
    peak = lambda rs: max((float(r["worker_max_rss_mb"]) for r in rs if r.get("worker_max_rss_mb")), default=float("nan"))  # noqa: E731
    a, b = peak(rows_short), peak(rows)
    slope = (b - a) / (len(rows) - len(rows_short)) if len(rows) > len(rows_short) else float("nan")
    print(f"  gaitopt batch --workers 1 on {len(rows)} trials: {w:.1f} s (exit {p.returncode}), worker peak {b:.0f} MB", flush=True)
    return {"n_short": len(rows_short), "n_long": len(rows), "peak_short_mb": a, "peak_long_mb": b, "mb_per_trial": slope,
            "projected_1000_mb": b + slope * (1000 - len(rows)), "wall_s": w, "exit": p.returncode,
            "ok": sum(r["status"] == "ok" for r in rows)}


def read_rows(path: Path) -> list:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--skip-opensim", action="store_true")
    ap.add_argument("--opensim-only", action="store_true", help="only the OpenSim comparison (skip the run/batch/resume timings)")
    ap.add_argument("--rounds", type=int, default=3, help="alternated --workers 1 / --workers 2 runs (default 3; medians reported)")
    ap.add_argument("--opensim-trials", type=int, default=40, metavar="N",
                    help="also compare the ik-id rows with OpenSim on N trials, a study-sized count (0: only at --trials; default 40)")
    ap.add_argument("--memory-trials", type=int, default=64, metavar="N",
                    help="also run --workers 1 on N trials (links of the same files) and report the worker's peak memory against the "
                    "study's: the growth per trial over a long batch (0: skip; default 64)")
    ap.add_argument("--compare-rev", metavar="REV", help="also time the per-trial compute of git revision REV against this tree, "
                    "alternating in this run (see compare_compute)")
    args = ap.parse_args(argv)
    global LOAD0
    LOAD0 = os.getloadavg()
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = shared_root()
    study = out / "study"
    trials = build_study(study, data, args.trials)
    n = len(trials)
    distinct = len({str(t["path"].resolve()) for t in trials})
    print(f"study: {n} trials ({distinct} distinct files, each linked under {-(-n // distinct)} names) in {len(SUBJECTS)} subjects")
    env = installed_env()
    results = {"n_trials": n, "n_distinct": distinct, "cpu_count": os.cpu_count()}

    fails, diffs = [], []
    if not args.opensim_only:
        # (1) separate gaitopt run calls (once per round, below)
        sep = out / "separate"

        def separate():
            shutil.rmtree(sep, ignore_errors=True)
            t_sep, cpu_sep, failed = 0.0, 0.0, []
            for t in trials:
                cmd = [*GAITOPT, "run", str(t["path"]), "--out", str(sep / t["subject"] / t["name"]), "--quiet"]
                if t["static"]:
                    cmd += ["--static", str(t["static"])]
                if t["forces"]:
                    cmd += ["--forces", str(t["forces"])]
                w, p = timed(cmd, env=env)
                t_sep += w
                cpu_sep += CPU["last"]
                if p.returncode != 0:
                    failed.append(f"{t['subject']}/{t['name']}: {(p.stderr or '').strip().splitlines()[-1:] }")
                print(f"  gaitopt run {t['subject']}/{t['name']}: {w:.1f} s, CPU {CPU['last']:.1f} s (exit {p.returncode})", flush=True)
            print(f"  {len(trials)} separate gaitopt run: {t_sep:.1f} s, CPU {cpu_sep:.1f} s", flush=True)
            return t_sep, cpu_sep, failed

        # (2)-(4) batch
        def batch(dest, *extra):
            w, p = timed([*GAITOPT, "batch", str(study), "--out", str(dest), "--quiet", *extra], env=env)
            print(f"  gaitopt batch {' '.join(extra)}: {w:.1f} s, CPU {CPU['last']:.1f} s (exit {p.returncode})", flush=True)
            if p.returncode not in (0, 1):
                print(p.stderr[-2000:])
            results[f"cpu_{'_'.join(extra)}"] = CPU["last"]
            return w, p.returncode

        b1, b2 = out / "batch_w1", out / "batch_w2"
        # the separate runs, --workers 1 and 2 alternated --rounds times (a fresh output each time): this machine's speed
        # moves by tens of percent from one half-minute to the next (--workers 1 took 12.9, 14.7 and 15.2 s in three
        # consecutive rounds), so one set of runs cannot tell 0.55 from 0.6; each ratio is taken within a round and the
        # medians are used
        seps, sep_cpus, w1s, w2s, ratios, ratios1 = [], [], [], [], [], []
        for _ in range(max(1, args.rounds)):
            t_sep, cpu_sep, fails = separate()
            for d in (b1, b2):
                shutil.rmtree(d, ignore_errors=True)
            w1, results["workers1_exit"] = batch(b1, "--workers", "1")
            w2, results["workers2_exit"] = batch(b2, "--workers", "2")
            seps.append(t_sep)
            sep_cpus.append(cpu_sep)
            w1s.append(w1)
            w2s.append(w2)
            ratios.append(w2 / w1)
            ratios1.append(w1 / t_sep)
        results["separate_rounds_s"], results["workers1_over_separate_rounds"] = seps, ratios1
        results["separate_s"], results["separate_cpu_s"] = float(np.median(seps)), float(np.median(sep_cpus))
        results["separate_failures"] = fails
        results["workers1_rounds_s"], results["workers2_rounds_s"], results["workers2_over_1_rounds"] = w1s, w2s, ratios
        results["workers1_s"], results["workers2_s"] = float(np.median(w1s)), float(np.median(w2s))
        results["workers2_over_1"] = float(np.median(ratios))
        results["workers1_over_separate"] = float(np.median(ratios1))
        results["resume_s"], results["resume_exit"] = batch(b1, "--workers", "1", "--resume")
        rows1 = read_rows(b1 / "batch.csv")
        rows2 = read_rows(b2 / "batch.csv")
        results["status_workers1"] = {f"{r['subject']}/{r['trial']}": r["status"] + (f" ({r['error']})" if r["error"] else "") for r in rows1}
        results["resumed_rows"] = sum(r["resumed"] == "1" for r in rows1)
        # why --workers 2 is not half of --workers 1: the trials' own time (time_total_s, in the worker) summed, and per worker
        for tag, rows in (("workers1", rows1), ("workers2", rows2)):
            per = {}
            for r in rows:
                if r.get("time_total_s"):
                    per[r["worker"]] = per.get(r["worker"], 0.0) + float(r["time_total_s"])
            results[f"{tag}_trial_time_s"] = sum(per.values())
            results[f"{tag}_trial_time_per_worker_s"] = sorted(per.values())
        rss = [float(r["worker_max_rss_mb"]) for r in rows1 + rows2 if r.get("worker_max_rss_mb")]
        results["worker_max_rss_mb"] = max(rss) if rss else None
        for t in trials:
            key = (t["subject"], t["name"])
            a, b, c = b1.joinpath(*key), b2.joinpath(*key), sep.joinpath(*key)
            if a.exists() and b.exists():
                d12, nf = max_rel_diff(a, b)
                d1s, _ = max_rel_diff(a, c) if c.exists() else (float("nan"), 0)
                diffs.append({"trial": "/".join(key), "files": nf, "w1_vs_w2": d12, "w1_vs_run": d1s})
        results["output_differences"] = diffs
        if args.memory_trials and args.memory_trials > n:
            results["memory"] = memory_growth(out, data, env, args.memory_trials, rows1)

    # OpenSim comparison: at the study's trial count, and (ik-id rows only) at a study-sized count
    py = opensim_python()
    if args.skip_opensim:
        osim = {"error": "skipped (--skip-opensim)"}
    elif py is None:
        osim = {"error": f"OpenSim 4.6 Python not found at {OPENSIM_PYTHON} (set GAITOPT_OPENSIM_PYTHON)"}
    else:
        osim = opensim_comparison(out, data, py, n, OSIM_TAGS, env, "osim", rounds=max(1, args.rounds))
        if args.opensim_trials and args.opensim_trials != n:
            osim["large"] = opensim_comparison(out, data, py, args.opensim_trials, ("w2_ik-id", "w1_ik-id"), env, "osim_large")
    results["opensim"] = osim
    if args.compare_rev:
        os_study = out / "osim_study"  # opensim_comparison's study at --trials, when it ran
        if not os_study.is_dir():
            d = data / S01
            for k in range(n):
                link(d / "subject01_walk1.trc", os_study / "s01" / f"walk{k}.trc")
                link(d / "subject01_walk1_grf.mot", os_study / "s01" / f"walk{k}_grf.mot")
        results["compare"] = compare_compute(out, study, os_study, args.compare_rev)

    # report
    r = results
    rows = []
    if not args.opensim_only:
        c1, c2, cr = r["cpu_--workers_1"], r["cpu_--workers_2"], r["cpu_--workers_1_--resume"]
        rows = [
        [f"{n} separate `gaitopt run` (median of the rounds)", f"{r['separate_s']:.1f}", f"{r['separate_cpu_s']:.1f}", "1", ""],
        ["`gaitopt batch --workers 1` (median of the rounds)", f"{r['workers1_s']:.1f}", f"{c1:.1f}",
         f"{r['workers1_over_separate']:.2f} of separate (median of {len(r['workers1_over_separate_rounds'])} rounds: "
         + ", ".join(f"{x:.2f}" for x in r["workers1_over_separate_rounds"]) + f"; CPU {c1 / r['separate_cpu_s']:.2f})", "≤ 0.6"],
        ["`gaitopt batch --workers 2`", f"{r['workers2_s']:.1f}", f"{c2:.1f}", f"{r['workers2_over_1']:.2f} of --workers 1 (median of "
         f"{len(r['workers2_over_1_rounds'])} alternated pairs: " + ", ".join(f"{x:.2f}" for x in r["workers2_over_1_rounds"]) + ")", "≤ 0.55"],
        ["`--resume` of the finished batch", f"{r['resume_s']:.1f}", f"{cr:.1f}", f"{r['resume_s'] / r['workers1_s']:.3f} of --workers 1", "≤ 0.05"],
        ]
    rows += opensim_rows(osim)
    big = osim.get("large") or {}
    rows += opensim_rows(big)
    for tag in ("w2_ik-id", "w1_ik-id"):  # the cost of one more trial: the slope between the two counts
        a, b = osim.get(f"gaitopt_{tag}_s"), big.get(f"gaitopt_{tag}_s")
        if a and b and "opensim_s" in osim and "opensim_s" in big and big["n_trials"] != osim["n_trials"]:
            dn = big["n_trials"] - osim["n_trials"]
            g1, o1 = (b - a) / dn, (big["opensim_s"] - osim["opensim_s"]) / dn
            big[f"marginal_{tag}"] = {"gaitopt_s_per_trial": g1, "opensim_s_per_trial": o1}
            rows.append([f"one more trial ({osim['n_trials']} → {big['n_trials']}): {tag.replace('_', ' ')}", f"{g1:.3f}", "",
                         f"OpenSim {o1:.3f} s per trial = {o1 / g1:.1f} × gaitopt", "≥ 10"])
    table = md_table(["what", "wall s", "CPU s", "ratio", "target"], rows)
    load = os.getloadavg()
    lines = [f"# Batch benchmark ({n} trials, {distinct} distinct, {os.cpu_count()} cores; load average at the start "
             f"{LOAD0[0]:.1f}/{LOAD0[1]:.1f}/{LOAD0[2]:.1f}, at the end {load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f})", "", table, ""]
    if not args.opensim_only:
        lines += [f"peak memory per worker: {r['worker_max_rss_mb']:.0f} MB (target ≤ 1536)" if r["worker_max_rss_mb"] else "peak memory: n/a",
                  f"resume kept {r['resumed_rows']} of {n} rows",
                  f"trial time in the workers (time_total_s summed): --workers 1 {r['workers1_trial_time_s']:.1f} s; --workers 2 "
                  f"{r['workers2_trial_time_s']:.1f} s ({r['workers2_trial_time_s'] / r['workers1_trial_time_s']:.2f} x: the same trials "
                  f"slower when both cores are busy), per worker " + " / ".join(f"{x:.1f}" for x in r["workers2_trial_time_per_worker_s"]) + " s",
                  "largest difference of any number in any .mot/.sto, relative to its column's largest magnitude: "
                  + ", ".join(f"{d['trial']}: w1 vs w2 {d['w1_vs_w2']:.1e}, w1 vs gaitopt run {d['w1_vs_run']:.1e}" for d in diffs),
                  "trial status (--workers 1): " + "; ".join(f"{k} {v}" for k, v in r["status_workers1"].items())]
        mem = r.get("memory")
        if mem:
            lines.append(f"memory over a long batch (--workers 1): worker peak {mem['peak_short_mb']:.0f} MB at {mem['n_short']} trials, "
                         f"{mem['peak_long_mb']:.0f} MB at {mem['n_long']} ({mem['ok']} ok, {mem['wall_s']:.0f} s): "
                         f"{mem['mb_per_trial']:+.2f} MB per trial, {mem['projected_1000_mb']:.0f} MB projected at 1000 trials (target ≤ 1536)")
    if fails:
        lines.append("gaitopt run failures: " + "; ".join(fails))
    if "compare" in results:
        lines += [""] + compare_table(results["compare"])
    for o in (osim, osim.get("large") or {}):
        if "error" in o:
            lines.append(f"OpenSim ({o.get('n_trials', n)} trials): {o['error']}")
    if "opensim_s" in osim:
        lines.append("like with like: `ik-id` rows run `gaitopt batch " + " ".join(LIKE_OPENSIM) + "` = per-frame IK (OpenSim's IK tool), "
                     "6 Hz low-pass and spline derivatives as OpenSim's ID tool, measured-GRF ID; files: ik.mot, marker_errors.sto, "
                     "id_measured_grf.sto, summary.json. The other OpenSim-model rows add trajectory IK, gait analysis, report (and figures/replay).")
    text = "\n".join(lines) + "\n"
    print(text)
    atomic_text(out / "batch_benchmark.md", text)
    atomic_text(out / "batch_benchmark.json", json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
