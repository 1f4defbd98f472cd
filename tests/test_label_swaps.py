"""Labelling errors found at reading: two markers' labels exchanged for some frames (undone), and pieces of a marker's
trajectory between gaps that are another marker's (read as missing)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gaitopt.io._markers import MISPLACED_EXCESS_M, find_label_swaps, find_misplaced_pieces


def _walker(T=240, rate=100.0, noise_m=5e-4, seed=0):
    """Markers on two rigid segments (a shank and a foot) swinging and walking forward, with white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    shank = np.array([[0.0, 0.05, 0.0], [0.0, -0.05, 0.0], [0.04, 0.0, -0.15], [-0.04, 0.0, -0.30]])
    foot = np.array([[-0.06, 0.0, -0.02], [0.16, 0.02, -0.02], [0.08, -0.04, 0.0], [0.10, 0.05, 0.01]])  # heel, toe, lat, med
    ang = 0.5 * np.sin(2 * np.pi * t)  # the shank swings about y, the foot rotates more
    p = np.empty((T, 8, 3))
    for k in range(T):
        base = np.array([1.2 * t[k], 0.0, 0.5])
        c, s = np.cos(ang[k]), np.sin(ang[k])
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        c2, s2 = np.cos(1.5 * ang[k]), np.sin(1.5 * ang[k])
        R2 = np.array([[c2, 0, s2], [0, 1, 0], [-s2, 0, c2]])
        ankle = base + R @ np.array([0.0, 0.0, -0.42])
        p[k, :4] = base + shank @ R.T
        p[k, 4:] = ankle + foot @ R2.T
    return p + rng.normal(0.0, noise_m, p.shape)


def _apply(p, perm):
    return np.take_along_axis(p, perm[:, :, None], axis=1)


def test_a_clean_trial_has_no_swap():
    perm, swaps = find_label_swaps(_walker())
    assert swaps == []
    np.testing.assert_array_equal(perm, np.tile(np.arange(8), (240, 1)))


@pytest.mark.parametrize("start, length", [(40, 10), (100, 1), (2, 30), (200, 40)])
def test_a_heel_toe_swap_is_undone_exactly(start, length):
    # heel (4) and toe (5) exchanged in frames start:start+length, also a single frame, from the third frame, to the end
    p = _walker()
    q = p.copy()
    q[start:start + length, [4, 5]] = q[start:start + length, [5, 4]]
    perm, swaps = find_label_swaps(q)
    np.testing.assert_array_equal(_apply(q, perm), p)
    assert [(a, b) for a, b, _ in swaps] == [(4, 5)]
    np.testing.assert_array_equal(np.flatnonzero(swaps[0][2]), np.arange(start, start + length))


def test_swaps_on_two_segments_at_once_are_each_undone():
    p = _walker()
    q = p.copy()
    q[50:70, [4, 5]] = q[50:70, [5, 4]]
    q[60:65, [0, 3]] = q[60:65, [3, 0]]
    perm, swaps = find_label_swaps(q)
    np.testing.assert_array_equal(_apply(q, perm), p)
    assert sorted((a, b) for a, b, _ in swaps) == [(0, 3), (4, 5)]


def test_a_swap_is_not_carried_across_a_gap():
    # the swap back falls in the toe's gap: the boundary after it cannot be seen; the labels after the gap are the
    # capture software's new guess, left as the file gives them, and the swap before it is still undone
    p = _walker()
    p[120:130, 5] = np.nan
    q = p.copy()
    q[100:125, [4, 5]] = q[100:125, [5, 4]]
    perm, swaps = find_label_swaps(q)
    fixed = _apply(q, perm)
    np.testing.assert_array_equal(fixed[:120], p[:120])
    np.testing.assert_array_equal(fixed[120:], q[120:])


@pytest.mark.parametrize("swapped", [slice(100, 130), slice(60, 90)])
def test_a_swap_that_starts_or_ends_at_a_gap_is_undone(swapped):
    # the heel is missing in frames 90-99: a swap from the gap's end (its start unseen) or up to the gap's start (its
    # end unseen) is still undone from its other boundary, the exchange being the shorter part of its stretch
    p = _walker()
    p[90:100, 4] = np.nan
    q = p.copy()
    q[swapped, [4, 5]] = q[swapped, [5, 4]]
    perm, swaps = find_label_swaps(q)
    np.testing.assert_array_equal(np.nan_to_num(_apply(q, perm)), np.nan_to_num(p))
    np.testing.assert_array_equal(np.flatnonzero(swaps[0][2]), np.arange(swapped.start, swapped.stop))


def test_markers_closer_than_the_jump_threshold_are_not_swapped_by_noise():
    # two markers 3 mm apart on one segment, each noisy: their noise never reads as an exchange
    p = _walker(noise_m=1e-3, seed=3)
    p[:, 7] = p[:, 6] + np.array([0.003, 0.0, 0.0]) + np.random.default_rng(4).normal(0, 1e-3, (len(p), 3))
    assert find_label_swaps(p)[1] == []


def test_a_trc_with_a_swap_reads_as_the_clean_file_with_a_warning(tmp_path):
    from gaitopt.io import read_trc
    from gaitopt.io.opensim import write_trc

    p = _walker()
    names = ["S1", "S2", "S3", "S4", "RHEE", "RTOE", "RLAT", "RMED"]
    times = np.arange(len(p)) / 100.0
    q = p.copy()
    q[80:92, [4, 5]] = q[80:92, [5, 4]]
    write_trc(tmp_path / "clean.trc", times, names, p, units="mm")
    write_trc(tmp_path / "swapped.trc", times, names, q, units="mm")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clean = read_trc(tmp_path / "clean.trc", vertical_axis="+z", forward_axis="+x")
    with pytest.warns(UserWarning, match=r"swapped\.trc: markers RHEE and RTOE exchange labels at 0\.800-0\.910 s \(12 frame"):
        fixed = read_trc(tmp_path / "swapped.trc", vertical_axis="+z", forward_axis="+x")
    np.testing.assert_array_equal(fixed.p_WM, clean.p_WM)
    assert any("RHEE/RTOE swapped back in 12 frame(s)" in n for n in fixed.provenance.notes)
    kept = read_trc(tmp_path / "swapped.trc", vertical_axis="+z", forward_axis="+x", fix_swaps=False)
    assert not np.array_equal(kept.p_WM, clean.p_WM)


@pytest.mark.parametrize("relative", ["opensim/gait2392_subject01/subject01_walk1.trc",
                                      "opensim/rajagopal_running/ExpData/motion_capture_run.trc",
                                      "c3d/walking/Vicon_analysis.c3d", "c3d/walking/walking2.c3d"])
def test_real_trials_have_no_swap_and_an_injected_one_is_undone(shared, relative):
    # no false swap on real trials (walking, running, two vendors, with gaps), and a 10-frame exchange of two of their
    # foot markers is undone exactly
    from gaitopt.io import read_trial

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = read_trial(shared(relative), fix_swaps=False)
    p = tr.p_WM
    assert find_label_swaps(p)[1] == []
    names = list(tr.marker_names)
    up = np.nanmedian(p[..., 2], axis=0)
    both = np.isfinite(p).all(axis=2)
    a, b = [int(i) for i in np.argsort(np.where(both.mean(axis=0) > 0.9, up, np.inf))[:2]]  # two low, mostly-seen markers
    s = int(np.flatnonzero(both[:, a] & both[:, b])[len(p) // 3])
    if not (both[s - 2:s + 12, a].all() and both[s - 2:s + 12, b].all()):
        pytest.skip(f"{relative}: {names[a]}/{names[b]} not seen around frame {s}")
    q = p.copy()
    q[s:s + 10, [a, b]] = q[s:s + 10, [b, a]]
    perm, swaps = find_label_swaps(q)
    np.testing.assert_array_equal(np.nan_to_num(_apply(q, perm)), np.nan_to_num(p))
    # and a piece of one of them between gaps that is the other's is found, and nothing else
    assert find_misplaced_pieces(p) == []
    r = p.copy()
    r[s - 3:s, a] = r[s + 10:s + 13, a] = np.nan
    r[s:s + 10, a] = r[s:s + 10, b]
    assert [(m, s0, t0) for m, s0, t0, *_ in find_misplaced_pieces(r)] == [(a, s, s + 10)], (names[a], names[b])


def test_a_piece_between_gaps_that_is_another_markers_is_found():
    # the toe (5) missing in frames 57-59 and 85-87, and its piece between the gaps the shank's lowest marker: the
    # piece is found (and only it); the same gaps with the toe's own data find nothing
    p = _walker()
    p[57:60, 5] = p[85:88, 5] = np.nan
    assert find_misplaced_pieces(p) == []
    q = p.copy()
    q[60:85, 5] = q[60:85, 3]
    (found,) = find_misplaced_pieces(q)
    assert found[:3] == (5, 60, 85) and found[3] > MISPLACED_EXCESS_M and found[4] < 0.005


def test_the_labels_a_file_gives_most_of_the_time_are_taken_as_right():
    # the toe holds the shank marker's path after a gap at frame 40 to the end: the majority, taken as the toe; its short
    # first piece is then the odd one out (read as missing), never the long one
    p = _walker()
    p[40:43, 5] = np.nan
    q = p.copy()
    q[43:, 5] = q[43:, 3]
    assert [f[:3] for f in find_misplaced_pieces(q)] == [(5, 0, 40)]


def test_a_trc_with_a_misplaced_piece_reads_it_as_missing(tmp_path):
    from gaitopt.io import read_trc
    from gaitopt.io.opensim import write_trc

    p = _walker()
    p[57:60, 5] = p[85:88, 5] = np.nan
    names = ["S1", "S2", "S3", "S4", "RHEE", "RTOE", "RLAT", "RMED"]
    times = np.arange(len(p)) / 100.0
    q = p.copy()
    q[60:85, 5] = q[60:85, 3]
    write_trc(tmp_path / "piece.trc", times, names, q, units="mm")
    with pytest.warns(UserWarning, match=r"piece\.trc: marker trajectory piece\(s\) between gaps .*RTOE at 0\.600-0\.840 s \(25 frame"):
        tr = read_trc(tmp_path / "piece.trc", vertical_axis="+z", forward_axis="+x")
    assert np.isnan(tr.p_WM[60:85, 5]).all() and np.isfinite(tr.p_WM[:57, 5]).all()
    assert any("RTOE left out at 0.600-0.840 s" in n for n in tr.provenance.notes)
    kept = read_trc(tmp_path / "piece.trc", vertical_axis="+z", forward_axis="+x", drop_misplaced=False)
    assert np.isfinite(kept.p_WM[60:85, 5]).all()


def test_keep_labels_reads_the_files_as_they_label_the_markers(tmp_path):
    # gaitopt run/batch --keep-labels: no repair, no repair warning; without it the swap is undone
    from gaitopt.cli import build_parser
    from gaitopt.cli._batch import options_from_args
    from gaitopt.cli._run import _read_trial
    from gaitopt.frames import R_WO, apply_rotation
    from gaitopt.io.opensim import write_trc

    p = _walker()
    q = p.copy()
    q[80:92, [4, 5]] = q[80:92, [5, 4]]
    names = ["S1", "S2", "S3", "S4", "RHEE", "RTOE", "RLAT", "RMED"]
    f = write_trc(tmp_path / "swapped.trc", np.arange(len(p)) / 100.0, names, apply_rotation(R_WO.T, q), units="mm")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        kept = _read_trial(str(f), keep_labels=True)
        fixed = _read_trial(str(f))
    said = [str(x.message) for x in w if "exchange labels" in str(x.message)]
    assert len(said) == 1  # only the repairing read
    np.testing.assert_allclose(kept.p_WM[80:92, 4], q[80:92, 4], atol=1e-6)
    np.testing.assert_allclose(fixed.p_WM[80:92, 4], p[80:92, 4], atol=1e-6)
    for argv, keep in ((["batch", str(tmp_path), "--out", str(tmp_path / "o")], False),
                       (["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--keep-labels"], True)):
        assert options_from_args(build_parser().parse_args(argv)).keep_labels is keep
    assert build_parser().parse_args(["run", str(f), "--keep-labels"]).keep_labels


def test_markers_without_rigid_neighbours_are_not_judged():
    # markers that each move on their own (no two keep their distance): a short piece at an extreme of the motion is
    # off its neighbours' median distances by more than 4 cm, yet nothing says it is another marker's (830 such pieces
    # had been found in 3000 frames of 60 markers before the rigidity condition)
    rng = np.random.default_rng(0)
    T, M = 1000, 20
    t = np.arange(T) / 100.0
    x = np.stack([0.3 * np.sin(t * (1 + 0.1 * m)) + 0.05 * m for m in range(M)], axis=1)
    p = np.stack([x, 0.5 * x, 0.2 * x + 1.0], axis=2) + rng.normal(0.0, 1e-3, (T, M, 3))
    for m in range(M):
        for s in rng.integers(0, T - 5, 10):
            p[s:s + 3, m] = np.nan
    assert find_misplaced_pieces(p) == []
