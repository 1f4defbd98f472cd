"""Regression tests for the input-layer bugs found by the user-style sweep (io-fixes branch)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

_PLATES_2_4 = ["c3d/walking/pc_real.c3d", "c3d/edge/TYPE-2.C3D", "c3d/edge/TYPE-4.C3D", "c3d/walking/Vicon_analysis.c3d",
               "c3d/walking/gait-pig.c3d", "c3d/edge/gait-pig-nz.c3d"]


# ------------------------------------------------------------------------------------------------
# 4. no numpy RuntimeWarning from reading a file (the CoP of unloaded type-2/4 plate samples)
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rel", _PLATES_2_4)
def test_reading_type_2_4_plates_emits_no_runtime_warning(shared, rel):
    from gaitopt.io import read_c3d
    from gaitopt.io._export import summarize_file

    path = shared(rel)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        trial = read_c3d(path, isolate=False)  # in this process, as `gaitopt inspect`'s child reads it
        summarize_file(str(path), isolate=False)
    runtime = [str(w.message) for w in rec if issubclass(w.category, RuntimeWarning)]
    assert runtime == []
    assert trial.forceplates


def test_unloaded_type_2_4_samples_have_nan_cop(shared):
    import ezc3d

    from gaitopt.io._c3d_child import _platforms_type_2_4

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        plates = _platforms_type_2_4(ezc3d.c3d(str(shared("c3d/walking/pc_real.c3d"))))
    assert plates
    for pf in plates:
        fz_zero = np.asarray(pf["force"])[2] == 0.0  # the plate's z is normal to it; pc_real's plates lie flat
        cop = np.asarray(pf["center_of_pressure"])
        assert np.isnan(cop[:2, fz_zero]).all()
