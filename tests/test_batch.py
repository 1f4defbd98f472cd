"""gaitopt batch: discovery, one calibration per subject, outputs equal to single runs, faults, resume, Dask."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gaitopt.batch import CSV_COLUMNS, RunOptions, TrialSpec, discover_trials, read_batch_csv, run_batch

pytestmark = pytest.mark.filterwarnings("ignore")

OPTS = RunOptions(mass_kg=72.0, height_m=1.75, plots=False, replay=False)
NUMERIC = [c for c in CSV_COLUMNS if c.startswith(("n_frames", "marker_", "grf_", "residual_"))]


def _write_trial(trial, folder: Path, stem: str) -> None:
    """The trial as OpenSim files: <stem>.trc and, with plates, <stem>_grf.mot in OpenSim's column convention."""
    from gaitopt.io import export_opensim, read_storage, write_storage

    paths = export_opensim(trial, folder, stem)
    if paths["grf"] is not None:
        st = read_storage(paths["grf"])
        labels = [re.sub(r"^ground_(force|torque)_(\d+)_", r"p\2_ground_\1_", lab) for lab in st.labels]
        write_storage(paths["grf"], st.times, labels, st.data, in_degrees=False, kind="mot")
        Path(paths["external_loads"]).unlink()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """S1: two synthetic walking trials (plates in <stem>_grf.mot) and a 3-frame static trial."""
    from gaitopt.synthetic import make_walking_trial

    root = tmp_path_factory.mktemp("study")
    syn = make_walking_trial(duration_s=0.8, n_balance_iterations=0)
    tr = syn.trial
    s1 = root / "S1"
    _write_trial(tr, s1, "walk_a")
    wobble = 0.002 * np.sin(2 * np.pi * 3 * tr.times)[:, None, None] * np.array([1.0, 0.0, 0.0])
    _write_trial(replace(tr, p_WM=tr.p_WM + wobble), s1, "walk_b")
    _write_trial(replace(tr, times=tr.times[:3], p_WM=tr.p_WM[:3], forceplates=()), s1, "Static01")
    return root


@pytest.fixture(scope="module")
def local_run(study, tmp_path_factory, shared):
    """The study plus a C3D whose markers match no model and can't be placed from the data (giant.c3d: every
    sample missing) and an empty C3D, on a 2-worker local pool."""
    out = tmp_path_factory.mktemp("batch") / "out"
    paths = [study, shared("c3d/edge/giant.c3d"), shared("c3d/edge/Empty.c3d")]
    res = run_batch(paths, out, options=OPTS, workers=2, progress=False)
    return res, out, paths


def _numbers_equal(a: Path, b: Path, rtol=1e-6):
    """Every file of folder ``a`` is in ``b`` with the same numbers (storage tables, JSON) or bytes."""
    from gaitopt.io import read_storage

    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert fa == fb
    for rel in fa:
        x, y = a / rel, b / rel
        if rel.suffix in (".mot", ".sto"):
            sx, sy = read_storage(x), read_storage(y)
            assert sx.labels == sy.labels, rel
            np.testing.assert_allclose(sx.times, sy.times, rtol=rtol, atol=1e-12)
            # each number to rtol of itself or of its column's scale: a joint moment crossing zero (8.6e-4 N·m) moved
            # by 2e-9 between the worker's pinned BLAS thread and the default threads, 4e-9 of its column's peak
            # (the largest such difference is 1e-8 N·m, the same before and after the consistent solve's EOM weight
            # moved to a floor point; which element falls near zero is chance)
            scale = np.nanmax(np.abs(sy.data), axis=0) if len(sy.data) else 0.0
            bad = ~(np.isclose(sx.data, sy.data, rtol=rtol, atol=0.0, equal_nan=True)
                    | (np.abs(sx.data - sy.data) <= rtol * np.maximum(scale, 1e-9)))
            assert not bad.any(), (str(rel), np.argwhere(bad)[:5].tolist(), sx.data[bad][:5], sy.data[bad][:5])
        elif rel.suffix == ".json":
            _json_close(json.loads(x.read_text()), json.loads(y.read_text()), rtol, str(rel))


def _json_close(x, y, rtol, where):
    if isinstance(x, dict):
        skip = {"timings_s", "source", "calibration_source"}  # and every wall-clock time (*time_s: solve_time_s, ...)
        keys = {k for k in x if k not in skip and not k.endswith("time_s")}
        assert keys == {k for k in y if k not in skip and not k.endswith("time_s")}, where
        for k in keys:
            _json_close(x[k], y[k], rtol, f"{where}.{k}")
    elif isinstance(x, list):
        assert len(x) == len(y), where
        for i, (u, v) in enumerate(zip(x, y)):
            _json_close(u, v, rtol, f"{where}[{i}]")
    elif isinstance(x, float) and isinstance(y, (int, float)):
        assert np.isclose(x, y, rtol=rtol, atol=1e-12) or (np.isnan(x) and np.isnan(y)), (where, x, y)
    elif not (isinstance(x, str) and ("/" in x or "time" in where)):
        assert x == y, (where, x, y)


def test_discovery_groups_by_folder_and_pairs_static(study, shared):
    specs = discover_trials([study])
    assert [(s.subject, s.name) for s in specs] == [("S1", "walk_a"), ("S1", "walk_b")]
    assert all(s.static.endswith("Static01.trc") and s.forces.endswith(f"{s.name}_grf.mot") for s in specs)
    # --static PATTERN overrides the name rule: now walk_b is the static trial
    specs = discover_trials([study], static_pattern="walk_b*")
    assert [s.name for s in specs] == ["Static01", "walk_a"] and specs[1].static.endswith("walk_b.trc")
    # a Plug-in Gait session: the calibration trial is paired by its name ("Calibration")
    specs = discover_trials([shared("c3d/walking")])
    assert "PiG_Calibration-FlatFoot-One" not in [s.name for s in specs]
    assert all(Path(s.static).name == "PiG_Calibration-FlatFoot-One.c3d" for s in specs)
    # SUBJECTS metadata: two files of one folder, two subjects
    specs = discover_trials([shared("c3d/walking/gait-pig.c3d"), shared("c3d/walking/PiG_Motion3_FF.c3d")], group_by="metadata")
    assert sorted(s.subject for s in specs) == ["A22", "flatFoot"]
    from gaitopt.errors import InputFileError

    with pytest.raises(InputFileError, match="no such file"):
        discover_trials([study / "nope"])


def test_discovery_keeps_symbolic_links_as_trials_of_their_folder(study, tmp_path):
    for name in ("one", "two"):
        (tmp_path / "S9").mkdir(exist_ok=True)
        (tmp_path / "S9" / f"{name}.trc").symlink_to(study / "S1" / "walk_a.trc")
    specs = discover_trials([tmp_path])
    assert [(s.subject, s.name, s.static) for s in specs] == [("S9", "one", None), ("S9", "two", None)]


def test_batch_outputs_equal_single_runs_and_faults_are_rows(local_run, study):
    from gaitopt.io import read_trial
    from gaitopt.pipeline import run, write_results

    res, out, _ = local_run
    status = {o.spec.key: o.status for o in res.outcomes}
    assert status == {"S1/walk_a": "ok", "S1/walk_b": "ok", "edge/giant": "failed", "edge/Empty": "failed"}
    assert res.n_calibrations == 1
    errors = {o.spec.name: o.error for o in res.outcomes if o.status != "ok"}
    assert "Empty.c3d" in errors["Empty"] and "\n" not in errors["Empty"]
    assert "giant.c3d" in errors["giant"] and "no marker has a position" in errors["giant"]
    # no half-written or failed trial folders, nothing temporary left behind
    assert not (out / "edge").exists()
    assert not [p for p in (out / "S1").iterdir() if p.name.startswith(".")]
    assert not list((out / ".batch" / "running").glob("*"))

    rows = {r["trial"]: r for r in read_batch_csv(out / "batch.csv")}
    assert list(rows) == ["walk_a", "walk_b", "Empty", "giant"]  # by subject (S1, edge), then name
    assert rows["walk_a"]["calibration"].startswith("subject") and rows["walk_a"]["error"] == ""
    assert rows["Empty"]["status"] == "failed" and rows["Empty"]["marker_rms_m"] == ""
    if (out / "S1" / "walk_a" / "cycles.csv").exists():  # write_results' gait-cycle table, combined with trial/subject
        with open(out / "cycles.csv", newline="") as f:
            assert next(csv.reader(f))[:2] == ["trial", "subject"]
    idx = (out / "index.html").read_text()
    assert 'href="S1/walk_a/report.html"' in idx and "Empty.c3d" in idx and idx.count('class="failed"') == 2

    # each trial's outputs equal a separate gaitopt run (its own calibration on the static trial)
    for name in ("walk_a", "walk_b"):
        spec = next(o.spec for o in res.outcomes if o.spec.name == name)
        from gaitopt.io import plates_from_storage

        trial = read_trial(spec.path)
        trial = replace(trial, forceplates=tuple(plates_from_storage(spec.forces, times=trial.times)))
        single = run(trial, model="humanoid", static=read_trial(spec.static), mass_kg=72.0, height_m=1.75, progress=False)
        ref = write_results(single, out.parent / f"single_{name}", plots=False, replay=False)
        _numbers_equal(out / "S1" / name, ref)
        s = json.loads((out / "S1" / name / "summary.json").read_text())
        assert np.isclose(float(rows[name]["marker_rms_m"]), s["marker_rms_m"], rtol=1e-12)
        assert np.isclose(float(rows[name]["grf_r_z_rmse_bw"]), s["grf"]["r"]["z"]["rmse_bw"], rtol=1e-12)
        # index.html: the trial's marker RMS (mm) and vertical GRF error (%BW, R / L) as batch.csv has them
        assert f"<td>{1000 * float(rows[name]['marker_rms_m']):.2f}</td>" in idx
        assert f"<td>{100 * float(rows[name]['grf_r_z_rmse_bw']):.1f} / {100 * float(rows[name]['grf_l_z_rmse_bw']):.1f}</td>" in idx
        assert s["model"]["calibrated"] and s["model"]["calibration_source"] == single.summary["model"]["calibration_source"]


def test_cli_resume_skips_unchanged_and_reruns_changed_and_failed(local_run, study, shared, tmp_path):
    from gaitopt.cli import main

    res, out, paths = local_run
    before = (out / "S1" / "walk_a" / "ik.mot").stat().st_mtime_ns
    argv = ["batch", *map(str, paths), "--out", str(out), "--mass", "72", "--height", "1.75", "--no-plots", "--no-replay", "--quiet"]
    t0 = time.perf_counter()
    assert main([*argv, "--resume", "--workers", "1"]) == 1  # the broken files still fail
    rows = {r["trial"]: r for r in read_batch_csv(out / "batch.csv")}
    assert rows["walk_a"]["resumed"] == "1" and rows["walk_b"]["resumed"] == "1" and rows["Empty"]["resumed"] == "0"
    assert (out / "S1" / "walk_a" / "ik.mot").stat().st_mtime_ns == before
    first = {k: rows["walk_a"][k] for k in NUMERIC}
    # a changed input is run again; options count as inputs
    s1 = tmp_path / "S1"
    shutil.copytree(study / "S1", s1)
    out2 = tmp_path / "out"
    shutil.copytree(out, out2)
    text = (s1 / "walk_b.trc").read_text().splitlines()
    text[-1] = text[-1].replace("\t", "\t ", 1)  # same numbers, other bytes: a changed file
    (s1 / "walk_b.trc").write_text("\n".join(text) + "\n")
    assert main(["batch", str(tmp_path), "--out", str(out2), "--mass", "72", "--height", "1.75", "--no-plots", "--no-replay",
                 "--quiet", "--resume", "--workers", "1"]) == 0
    rows2 = {r["trial"]: r for r in read_batch_csv(out2 / "batch.csv")}
    assert rows2["walk_a"]["resumed"] == "1" and rows2["walk_b"]["resumed"] == "0" and rows2["walk_b"]["status"] == "ok"
    # worker count does not change the numbers (walk_b re-run on 1 worker, 2 in the first batch)
    for k in NUMERIC:
        assert rows2["walk_b"][k] == rows["walk_b"][k], k
    assert first == {k: rows2["walk_a"][k] for k in NUMERIC}
    assert time.perf_counter() - t0 > 0
    # usage errors: exit 2
    assert main(["batch", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(SystemExit) as e:
        main(["batch", str(tmp_path), "--out", str(tmp_path / "x"), "--workers", "0"])
    assert e.value.code == 2


def test_timeout_and_killed_worker_fail_only_that_trial(study, tmp_path):
    specs = discover_trials([study])
    out = tmp_path / "out"
    res = run_batch(specs[:1], out, options=OPTS, workers=1, timeout_s=0.2, progress=False)
    assert res.outcomes[0].status == "failed" and "timed out after 0.2 s" in res.outcomes[0].error
    assert not (out / "S1" / "walk_a").exists()

    # kill the worker running walk_a; walk_b runs on a recreated pool
    killed = {}

    def killer():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for f in (out / ".batch" / "running").glob("S1__walk_a.*"):
                pid = int(f.read_text())
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid
                return
            time.sleep(0.05)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    res = run_batch(specs, out, options=OPTS, workers=1, progress=False)
    th.join(5)
    assert killed, "walk_a never started"
    by = {o.spec.name: o for o in res.outcomes}
    assert by["walk_a"].status == "failed" and "worker process died" in by["walk_a"].error
    assert by["walk_b"].status == "ok"
    assert not (out / "S1" / "walk_a").exists()
    assert not [p.name for p in (out / "S1").iterdir() if p.name.startswith(".")]  # no partial folder left


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dask_cluster_gives_the_local_pool_numbers(local_run, study, tmp_path):
    pytest.importorskip("distributed")
    from distributed import Client

    _, out_local, _ = local_run
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0", "--no-show"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1", "--nworkers", "1",
                                           "--no-nanny", "--dashboard-address", ":0", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        with Client(addr, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            assert len(client.scheduler_info()["workers"]) == 2
            out = tmp_path / "dask_out"
            res = run_batch([study], out, options=OPTS, executor=client.get_executor(), progress=False)
        assert res.n_ok == 2
        local = {r["trial"]: r for r in read_batch_csv(out_local / "batch.csv")}
        remote = {r["trial"]: r for r in read_batch_csv(out / "batch.csv")}
        assert {r["worker"] for r in remote.values()} != {local["walk_a"]["worker"]}
        for name in ("walk_a", "walk_b"):
            for k in NUMERIC:
                assert remote[name][k] == local[name][k], (name, k)
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_an_executor_with_threads_gives_the_local_pool_numbers(local_run, study, tmp_path):
    """A thread pool (as a Dask worker with more than one thread) runs a subject's trials at once in one process, on its
    one calibration: with the threads switching every 10 µs they give the process pool's numbers (no trial's solve
    changes state another one reads: a shared Model's own Drake context, set by two threads, gives wrong inverse
    dynamics)."""
    from concurrent.futures import ThreadPoolExecutor

    _, out_local, _ = local_run
    out = tmp_path / "threads_out"
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # threads switch every 10 µs: inside any sequence of Drake calls
    try:
        with ThreadPoolExecutor(max_workers=2) as ex:
            res = run_batch([study], out, options=OPTS, executor=ex, progress=False)
    finally:
        sys.setswitchinterval(interval)
    assert res.n_ok == 2
    local = {r["trial"]: r for r in read_batch_csv(out_local / "batch.csv")}
    threaded = {r["trial"]: r for r in read_batch_csv(out / "batch.csv")}
    for name in ("walk_a", "walk_b"):
        for k in NUMERIC:
            assert threaded[name][k] == local[name][k], (name, k)


def test_threads_of_one_worker_run_its_trials_one_at_a_time_with_their_own_warnings(shared, tmp_path):
    """Two trials given to one process's two threads at once: each row has its own warnings (the process-wide warning
    capture of one trial no longer takes the other's: before, one row had both trials' warnings and the other none)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    src = shared("c3d/walking/gait-pig.c3d")
    for k in range(2):
        (tmp_path / "in" / f"s{k}").mkdir(parents=True)
        os.symlink(src, tmp_path / "in" / f"s{k}" / f"gait-pig_{k}.c3d")
    opts = RunOptions(plots=False, replay=False, outputs="ik-id")
    serial = run_batch([tmp_path / "in"], tmp_path / "serial", options=opts, workers=1, progress=False)
    assert serial.n_ok == 2
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    try:
        with ThreadPoolExecutor(max_workers=2) as ex:
            res = run_batch([tmp_path / "in"], tmp_path / "threads", options=opts, executor=ex, progress=False)
    finally:
        sys.setswitchinterval(interval)
    assert res.n_ok == 2
    a = {r["trial"]: r for r in read_batch_csv(tmp_path / "serial" / "batch.csv")}
    b = {r["trial"]: r for r in read_batch_csv(tmp_path / "threads" / "batch.csv")}
    for name in a:
        assert a[name]["warnings"], "gait-pig warns (no mass in the file): the test needs a warning"
        assert b[name]["warnings"] == a[name]["warnings"], name
        for k in NUMERIC:
            assert b[name][k] == a[name][k], (name, k)


def test_combined_cycles_csv_takes_every_trial_file_with_trial_and_subject(tmp_path):
    from gaitopt.batch import BatchResult, TrialOutcome, combine_cycles

    outs = []
    for subj, name, text in (("S1", "a", "side,cycle,duration_s\nR,1,1.1\nL,1,1.2\n"), ("S2", "b", "side,duration_s,speed_mps\nR,1.0,1.3\n"),
                             ("S2", "c", None)):
        d = tmp_path / subj / name
        d.mkdir(parents=True)
        if text:
            (d / "cycles.csv").write_text(text)
        outs.append(TrialOutcome(TrialSpec(name, subj, str(d / "x.c3d")), "ok", "", {}, d))
    res = BatchResult(tmp_path, tuple(outs), 0.0)
    path = combine_cycles(res, tmp_path / "cycles.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["trial", "subject", "side", "cycle", "duration_s", "speed_mps"]
    assert [(r["trial"], r["subject"], r["side"], r["duration_s"], r["speed_mps"]) for r in rows] == [
        ("a", "S1", "R", "1.1", ""), ("a", "S1", "L", "1.2", ""), ("b", "S2", "R", "1.0", "1.3")]
    # a header-only file adds its columns, no row
    (tmp_path / "S2" / "c" / "cycles.csv").write_text("side,stride_m\n")
    combine_cycles(res, tmp_path / "cycles.csv")
    with open(tmp_path / "cycles.csv", newline="") as f:
        assert next(csv.reader(f))[-1] == "stride_m" and len(f.read().splitlines()) == 3
    (tmp_path / "S2" / "c" / "cycles.csv").unlink()
    # no trial with cycles: no combined file (and a stale one removed)
    res = BatchResult(tmp_path, (outs[2],), 0.0)
    assert combine_cycles(res, tmp_path / "cycles.csv") is None and not (tmp_path / "cycles.csv").exists()


def test_study_cycles_figure_shows_each_trials_mean_cycle_and_the_farthest_when_capped(tmp_path):
    from gaitopt import plots
    from gaitopt.batch import BatchResult, TrialOutcome, write_index, write_study_cycles

    pct = np.arange(101)
    outs = []
    for k in range(6):  # trial t5 is the outlier: its knee 30 deg off the others
        d = tmp_path / "S1" / f"t{k}"
        d.mkdir(parents=True)
        lines = ["variable,side,cycle,percent,value"]
        for c in (1, 2):  # two cycles a trial, 2 deg apart: the trial's mean is between them
            knee = -60 * np.sin(np.pi * pct / 100) ** 2 + k + (30 if k == 5 else 0) + (c - 1.5) * 2
            lines += [f"knee_angle,R,{c},{p},{v:.6g}" for p, v in zip(pct, knee)]
            lines += [f"step_width,R,{c},{p},1" for p in pct]  # a variable the figure does not draw
        (d / "cycles.csv").write_text("\n".join(lines) + "\n")
        outs.append(TrialOutcome(TrialSpec(f"t{k}", "S1", str(d / "x.c3d")), "ok", "", {}, d))
    res = BatchResult(tmp_path, tuple(outs), 0.0)
    path = write_study_cycles(res, tmp_path / "cycles.svg")
    svg = path.read_text()
    assert all(f"<title>S1/t{k} (R)</title>" in svg for k in range(6)) and "(6 trials)" in svg and "knee angle" in svg
    assert "step_width" not in svg and "hip flexion" not in svg  # only the key variables the trials have
    write_index(res, tmp_path / "index.html")
    assert 'data="cycles.svg"' in (tmp_path / "index.html").read_text()
    # the mean cycle per trial: t0's mean at 0 % is exactly 0 (its two cycles at -1 and +1)
    from gaitopt.batch import _trial_cycle_means

    np.testing.assert_allclose(_trial_cycle_means(tmp_path / "S1" / "t0" / "cycles.csv", {"knee_angle"})[("knee_angle", "R")],
                               -60 * np.sin(np.pi * pct / 100) ** 2, atol=1e-4)
    # each trial's deviation from the others' mean (leave-one-out): t5 35 deg from the others' 2, t0 0 from their 9
    from gaitopt.batch import cycle_deviations, study_curves

    dev = cycle_deviations(study_curves(res))
    assert dev["S1/t5"] == pytest.approx(33.0, abs=1e-3) and dev["S1/t0"] == pytest.approx(9.0, abs=1e-3)
    assert max(dev, key=dev.get) == "S1/t5" and len(dev) == 6
    assert cycle_deviations(study_curves(BatchResult(tmp_path, outs[:1], 0.0))) == {}  # one trial: nothing to compare with
    # capped: the trials farthest from the mean are the ones drawn, the outlier among them
    curves = {("knee_angle", "R"): [(f"t{k}", _trial_cycle_means(o.out_dir / "cycles.csv", {"knee_angle"})[("knee_angle", "R")])
                                    for k, o in enumerate(outs)]}
    capped = plots.study_cycles_svg(curves, title="x", max_lines=2)
    assert "<title>t5 (R)</title>" in capped and "<title>t0 (R)</title>" in capped and "<title>t2 (R)</title>" not in capped
    assert "2 farthest shown" in capped
    # no trial with cycles: no figure, a stale one removed, and the index links none
    res = BatchResult(tmp_path, (), 0.0)
    assert write_study_cycles(res, tmp_path / "cycles.svg") is None and not (tmp_path / "cycles.svg").exists()
    write_index(res, tmp_path / "index.html")
    assert "cycles.svg" not in (tmp_path / "index.html").read_text()


def test_cluster_only_trial_beside_a_protocol_static_runs_as_gaitopt_run_does(shared, tmp_path):
    """A folder's static trial with Plug-in Gait labels and a trial of clusters only (pc_real): the batch's
    calibration key raised 'match no shipped marker set' for the cluster trial and failed it, where
    ``gaitopt run TRIAL --static STATIC`` places its clusters from its own motion."""
    from gaitopt.batch import _calibration_key
    from gaitopt.io import read_c3d

    folder = tmp_path / "study" / "subj"
    folder.mkdir(parents=True)
    (folder / "pc_real.c3d").symlink_to(shared("c3d/walking/pc_real.c3d"))
    (folder / "PiG_Calibration-FlatFoot-One.c3d").symlink_to(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d"))
    specs = discover_trials([tmp_path / "study"])
    assert [s.name for s in specs] == ["pc_real"] and specs[0].static.endswith("PiG_Calibration-FlatFoot-One.c3d")
    key = _calibration_key(read_c3d(folder / "pc_real.c3d"), None, RunOptions())
    assert key["sets"] == []
    res = run_batch(specs, tmp_path / "out", options=RunOptions(plots=False, replay=False), workers=1, progress=False)
    (o,) = res.outcomes
    assert o.status == "ok", o.error
    assert float(o.row["marker_rms_m"]) < 0.02  # its clusters placed from its motion (run --static: 4.8 mm)


def test_a_pool_broken_before_the_first_trial_is_recreated():
    # the local pool's workers start before the trials are found (run_batch): one killed while starting leaves a pool
    # that refuses every submit; the driver recreates it once and the trials run (before: BrokenProcessPool, no batch.csv)
    from gaitopt import batch

    holder = {"ex": batch.local_executor(1, model=None)}
    try:
        holder["ex"].submit(int).result(timeout=120)
        for p in list(holder["ex"]._processes.values()):  # noqa: SLF001 - the test kills the pool's worker
            os.kill(p.pid, signal.SIGKILL)
        deadline = time.time() + 30
        while time.time() < deadline and not holder["ex"]._broken:  # noqa: SLF001
            time.sleep(0.05)

        def recreate():
            holder["ex"].shutdown(wait=False, cancel_futures=True)
            holder["ex"] = batch.local_executor(1, model=None)

        got = []
        batch._drive([{"a": 1}, {"b": 2, "c": 3}], len, lambda: holder["ex"], recreate, 1, 1,
                     lambda job, r, err: got.append((r, err)), batch._NullCtx())
        assert sorted(got) == [(1, None), (2, None)]
    finally:
        holder["ex"].shutdown(wait=True)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork is used on Linux only")
def test_the_pool_forks_only_from_a_single_threaded_process():
    # gaitopt batch's parent keeps to the standard library until its pool exists, so its workers are forked (no new
    # interpreter, no re-import); with any other thread alive (here a Python one; numpy's OpenBLAS pool counts too)
    # forking could copy a held lock into the child, so the pool spawns
    code = ("import threading, sys; from gaitopt.batch import _start_method, _quiet_tqdm; "
            "m1 = _start_method(); bar = _quiet_tqdm()(total=3, disable=None); m2 = _start_method(); "
            "e = threading.Event(); t = threading.Thread(target=e.wait); t.start(); m3 = _start_method(); e.set(); t.join(); "
            "print(m1, m2, m3, 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    # single-threaded: fork; the batch's progress bar starts no thread; another thread: spawn; numpy not loaded
    assert out.stdout.split() == ["fork", "fork", "spawn", "False"]
    with_monitor = subprocess.run([sys.executable, "-c", "import tqdm; from gaitopt.batch import _start_method; "
                                   "b = tqdm.tqdm(total=3, disable=None); print(_start_method())"],
                                  capture_output=True, text=True, timeout=60)
    assert with_monitor.stdout.split() == ["spawn"]  # the plain bar's monitor thread would have made it spawn


def test_the_parent_loads_no_numpy(study, shared, tmp_path):
    # the parent finds the trials (a C3D's SUBJECTS:IS_STATIC flag, file names) while its workers start, and records
    # each finished trial while they wait for their next one: it leaves the cores to them (numpy and gaitopt.io:
    # 0.25 s, which stalled both workers after their first trial)
    paths = [str(study), str(shared("c3d/walking/PiG_Calibration-FlatFoot-One.c3d")), str(shared("c3d/walking/gait-pig.c3d"))]
    code = f"""
import sys
from pathlib import Path
from gaitopt.batch import discover_trials, BatchResult, TrialOutcome, _write_state, write_batch_csv, write_index, combine_cycles
specs = discover_trials({paths!r})
out = Path({str(tmp_path)!r})
outs = []
for s in specs:
    d = out / s.subject / s.name
    d.mkdir(parents=True)
    (d / "cycles.csv").write_text("side,cycle\\nR,1\\n")
    _write_state(out, s, "h", {{"status": "ok", "row": {{"trial": s.name, "marker_rms_m": 0.01}}, "files": ["cycles.csv"]}})
    outs.append(TrialOutcome(s, "ok", "", {{"trial": s.name, "subject": s.subject, "status": "ok", "marker_rms_m": 0.01}}, d))
res = BatchResult(out, tuple(outs), 1.0)
write_batch_csv(res, out / "batch.csv"); write_index(res, out / "index.html"); combine_cycles(res, out / "cycles.csv")
print(len(specs), "numpy" in sys.modules)
"""
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert got.returncode == 0, got.stderr
    n, numpy_loaded = got.stdout.split()
    assert int(n) == 3 and numpy_loaded == "False"  # walk_a, walk_b and gait-pig; the PiG calibration is static
    assert len(read_batch_csv(tmp_path / "batch.csv")) == 3 and (tmp_path / "index.html").is_file()
    with open(tmp_path / "cycles.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 3


def _non_builtin_leaves(x, path=""):
    """Paths of the values in ``x`` (dicts, lists, tuples) that are not plain Python str/int/float/bool/None."""
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _non_builtin_leaves(v, f"{path}/{k}")]
    if isinstance(x, (list, tuple)):
        return [p for i, v in enumerate(x) for p in _non_builtin_leaves(v, f"{path}[{i}]")]
    return [] if x is None or type(x) in (str, int, float, bool) else [f"{path}: {type(x).__module__}.{type(x).__name__}"]


def test_what_a_worker_sends_back_is_plain_python(study, tmp_path):
    # a numpy value in a worker's answer makes the batch's parent import numpy to unpickle it (0.04-0.08 s, on the
    # critical path: both workers wait for their next trial meanwhile), as the subject calibration's priors once did
    from dataclasses import asdict

    from gaitopt import batch

    static = str(study / "S1" / "Static01.trc")
    cal = batch._calibrate_subject({"subject": "S1", "first_trial": str(study / "S1" / "walk_a.trc"), "static": static,
                                    "options": asdict(OPTS)})
    assert cal["ok"], cal
    assert _non_builtin_leaves(cal) == []
    spec = next(s for s in discover_trials([str(study)]) if s.name == "walk_a")
    res = batch._run_job({"kind": "trial", "spec": asdict(spec), "options": asdict(OPTS), "out_dir": str(tmp_path / "S1" / "walk_a"),
                          "calibration": cal})
    assert res["status"] == "ok", res
    assert _non_builtin_leaves(res) == []


def test_consistent_batch_rows_equal_the_trials_summary_and_a_single_run(study, tmp_path):
    """``--consistent`` in a batch: each trial's files equal a separate ``run(..., consistent=True)``'s and its
    batch.csv row carries the consistent block's residuals, marker RMS and kinematic change (here without plates: the
    split's loads as the known loads, the default)."""
    from gaitopt.io import read_trial
    from gaitopt.pipeline import run, write_results

    with pytest.raises(ValueError, match="ik-id"):
        RunOptions(consistent=True, outputs="ik-id")
    spec = next(s for s in discover_trials([str(study)]) if s.name == "walk_a")
    opts = replace(OPTS, grf="estimated", consistent=True)
    res = run_batch([spec], tmp_path / "out", options=opts, workers=1, progress=False)
    assert [o.status for o in res.outcomes] == ["ok"], res.outcomes[0].error
    out = tmp_path / "out" / "S1" / "walk_a"
    s = json.loads((out / "summary.json").read_text())
    c = s["consistent"]
    assert "known loads" in c["loads"]
    row = read_batch_csv(tmp_path / "out" / "batch.csv")[0]
    assert row["consistent_loads"] == "estimated"
    assert float(row["consistent_residual_force_rms_n"]) == pytest.approx(c["residuals"]["after"]["force_rms_n"], rel=1e-12)
    assert float(row["consistent_marker_rms_m"]) == pytest.approx(c["marker_rms_m"]["after"], rel=1e-12)
    assert float(row["consistent_max_rotation_change_deg"]) == pytest.approx(c["max_rotation_rms_change_deg"], rel=1e-12)
    assert int(row["consistent_iterations"]) == c["iterations"] and float(row["time_consistent_s"]) > 0
    single = run(read_trial(spec.path), model="humanoid", static=read_trial(spec.static), grf="estimated", mass_kg=72.0,
                 height_m=1.75, consistent=True, progress=False)
    ref = write_results(single, tmp_path / "single", plots=False, replay=False)
    # the batch's outputs equal the single run's (as every batch output: to 1e-6 relative; the worker pins BLAS to one
    # thread, so the last digits may move with the BLAS kernel)
    _numbers_equal(out, ref)
    idx = (tmp_path / "out" / "index.html").read_text()
    assert "consistent residual (N)" in idx and f"<td>{float(row['consistent_residual_force_rms_n']):.2f}</td>" in idx


def test_a_worker_keeps_no_model_per_trial_and_a_bounded_number_of_subject_calibrations(study, tmp_path, monkeypatch):
    # a batch of hundreds of trials: each trial's models were kept alive by the kinematic-tree cache (a WeakKeyDictionary
    # whose values held their keys), +1.5 MB per trial in a worker; and every subject's calibration stayed in it
    import gc
    from dataclasses import asdict

    from gaitopt import batch
    from gaitopt.model.model import Model

    def live_models():
        gc.collect()
        return sum(isinstance(o, Model) for o in gc.get_objects())

    static = str(study / "S1" / "Static01.trc")
    cal = batch._calibrate_subject({"subject": "S1", "first_trial": str(study / "S1" / "walk_a.trc"), "static": static,
                                    "options": asdict(OPTS)})
    assert cal["ok"], cal
    spec = next(s for s in discover_trials([str(study)]) if s.name == "walk_a")
    monkeypatch.setattr(batch, "_WORKER", {"models": {}, "calibrations": {}, "pinned": True})
    counts = []
    for i in range(3):
        for payload in (cal, None):  # the subject's calibration, and the trial calibrated on itself
            res = batch._run_job({"kind": "trial", "spec": asdict(spec), "options": asdict(OPTS),
                                  "out_dir": str(tmp_path / f"r{i}" / str(payload is None)), "calibration": payload})
            assert res["status"] == "ok", res
        counts.append(live_models())
    assert counts[0] >= 1  # the subject's calibrated model, kept for its next trials
    assert counts[1] == counts[0] and counts[2] == counts[0], counts

    # the subject calibrations a worker keeps: the most recently used, at most WORKER_CALIBRATIONS
    monkeypatch.setattr(batch, "WORKER_CALIBRATIONS", 2)
    payloads = [dict(cal, sdf_text=cal["sdf_text"] + f"\n<!-- subject {k} -->\n") for k in range(3)]
    first = batch._calibration_from_payload(payloads[0])
    batch._calibration_from_payload(payloads[1])
    assert batch._calibration_from_payload(payloads[0]) is first  # used again: kept, now the most recent
    batch._calibration_from_payload(payloads[2])  # drops payloads[1], the least recently used
    assert len(batch._WORKER["calibrations"]) == 2
    assert batch._calibration_from_payload(payloads[0]) is first


def test_a_fault_in_the_study_figure_costs_the_figure_not_batch_csv(study, tmp_path, monkeypatch):
    from gaitopt import batch

    def broken(*a, **k):
        raise RuntimeError("figure failed")

    out = tmp_path / "out"
    out.mkdir()
    (out / "cycles.svg").write_text("<svg>an earlier batch's</svg>")
    monkeypatch.setattr(batch, "write_study_cycles", broken)
    monkeypatch.setattr(batch, "cycle_deviations", broken)
    with pytest.warns(UserWarning, match="figure failed"):
        res = run_batch([str(study)], out, options=replace(OPTS, outputs="ik-id"), workers=1, progress=False)
    assert res.n_ok >= 1 and len(read_batch_csv(out / "batch.csv")) == len(res.outcomes)
    assert not (out / "cycles.svg").exists() and "cycles.svg" not in (out / "index.html").read_text()


def test_the_workers_cycle_means_are_the_files_and_resume_keeps_them(shared, tmp_path):
    # the study figure's per-trial means come from the workers (in parallel) and the state (--resume), not from the
    # parent reading every trial's cycles.csv at the end: the same numbers as reading the file, the same figure resumed
    from dataclasses import asdict

    from gaitopt.batch import _study_variables, _trial_cycle_means

    d = tmp_path / "S"
    d.mkdir()
    for name in ("a", "b"):
        (d / f"{name}.c3d").symlink_to(shared("c3d/walking/gait-pig.c3d"))
    out = tmp_path / "out"
    opts = replace(OPTS, mass_kg=None, height_m=None)
    res = run_batch([str(d)], out, options=opts, workers=1, progress=False)
    assert res.n_ok == 2
    wanted = {v for v, _ in _study_variables()}
    for o in res.outcomes:
        assert o.cycle_means and _non_builtin_leaves(o.cycle_means) == []
        from_file = _trial_cycle_means(o.out_dir / "cycles.csv", wanted)
        assert set(o.cycle_means) == {f"{v}|{s}" for v, s in from_file}
        for (v, s), y in from_file.items():
            np.testing.assert_array_equal(np.array(o.cycle_means[f"{v}|{s}"]), y)
    svg = (out / "cycles.svg").read_text()
    with open(out / "spatiotemporal.csv", newline="") as f:  # the trials' spatio-temporal tables in one
        st = list(csv.DictReader(f))
    assert {r["trial"] for r in st} == {"a", "b"} and {"parameter", "side", "mean"} <= set(st[0])
    assert len(st) == 2 * len((out / "S" / "a" / "spatiotemporal.csv").read_text().splitlines()[1:])
    index = (out / "index.html").read_text()
    assert 'href="cycles.csv"' in index and 'href="spatiotemporal.csv"' in index
    again = run_batch([str(d)], out, options=opts, workers=1, progress=False, resume=True)
    assert again.n_resumed == 2 and all(o.cycle_means for o in again.outcomes)
    assert (out / "cycles.svg").read_text() == svg
    # resumed whole, the figure and deviations are kept as they were: the parent loads no numpy for them
    code = ("import sys; from dataclasses import replace; from gaitopt.batch import run_batch, RunOptions; "
            f"r = run_batch([{str(d)!r}], {str(out)!r}, options=RunOptions(**{asdict(opts)!r}), workers=1, progress=False, "
            "resume=True); print(r.n_resumed, 'numpy' in sys.modules)")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert got.returncode == 0, got.stderr
    assert got.stdout.split() == ["2", "False"]
    assert (out / "cycles.svg").read_text() == svg
    rows = read_batch_csv(out / "batch.csv")
    assert all(r["cycles_deviation_deg"] == "0" or float(r["cycles_deviation_deg"]) == 0.0 for r in rows)  # two copies of one file


def test_within_subject_deviation_tells_an_odd_trial_from_an_odd_subject(tmp_path):
    from gaitopt.batch import BatchResult, TrialOutcome, cycle_deviations, subject_cycle_deviations

    base = -60 * np.sin(np.pi * np.arange(101) / 100) ** 2
    # S2 walks 20 deg apart from the others, consistently; S1's "odd" trial is unlike S1's other two
    trials = {("S1", "a"): 0.0, ("S1", "b"): 1.0, ("S1", "odd"): 15.0, ("S2", "a"): 20.0, ("S2", "b"): 21.0, ("S2", "c"): 22.0,
              ("S3", "alone"): 0.0}
    outs = tuple(TrialOutcome(TrialSpec(n, s, str(tmp_path / f"{s}{n}.c3d")), "ok", "", {}, tmp_path) for s, n in trials)
    curves = {("knee_angle", "R"): [(f"{s}/{n}", base + off) for (s, n), off in trials.items()]}
    study = cycle_deviations(curves)
    within = subject_cycle_deviations(curves, BatchResult(tmp_path, outs, 0.0))
    # the odd subject: far from the study, near its own trials; the odd trial: hidden in the study, plain within S1
    assert study["S2/a"] == pytest.approx(20 - 59 / 6) and within["S2/a"] == pytest.approx(1.5)
    assert study["S1/odd"] == pytest.approx(15 - 64 / 6) and within["S1/odd"] == pytest.approx(14.5)
    assert "S3/alone" not in within and "S3/alone" in study  # alone in its subject: nothing to compare with


def test_the_study_figure_reads_cycles_of_the_length_the_gait_analysis_writes():
    # batch._trial_cycle_means holds the samples per cycle as a literal (gaitopt.gait.cycles would load Drake in the parent)
    import inspect

    from gaitopt import batch
    from gaitopt.gait.cycles import N_POINTS

    assert f"N_POINTS = {N_POINTS}" in inspect.getsource(batch._trial_cycle_means)
