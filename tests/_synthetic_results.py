"""The synthetic walking trial run through the stages with its true kinematics, for report and gait-analysis tests."""

from __future__ import annotations

import warnings


def synthetic_results(*, source: str, duration_s: float = 3.5, **trial_options):
    """The synthetic trial's true kinematics, the GRF estimated from them, the true loads assigned as plates
    and inverse dynamics with the estimate, packed as ``gaitopt.pipeline.Results``.

    Parameters
    ----------
    source : str
        ``summary["source"]`` (the summary also gets ``n_frames`` and the model's name and mass).
    duration_s : float
        Trial length, s (3.5 s: two complete strides per side).
    **trial_options
        Passed to :func:`gaitopt.synthetic.make_walking_trial`.

    Returns
    -------
    (SyntheticTrial, Model, Results)
    """
    from gaitopt.dynamics import inverse_dynamics
    from gaitopt.grf import assign_plates_to_feet, estimate_grf
    from gaitopt.model import load_model
    from gaitopt.pipeline import Results
    from gaitopt.synthetic import make_walking_trial

    s = make_walking_trial(duration_s=duration_s, **trial_options)
    m = load_model(s.model_name, height_m=s.height_m, mass_kg=s.mass_kg, markerset=s.markerset)
    kin = s.kinematics
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = estimate_grf(m, kin)
        meas = assign_plates_to_feet(s.trial, m, kin.q, times=kin.times)
    ide = inverse_dynamics(m, kin, est, loads_source="estimated")
    res = Results(trial=s.trial, model=m, kinematics=kin, grf_estimated=est, grf_measured=meas, id_estimated=ide,
                  summary={"source": source, "n_frames": kin.n_frames, "model": {"model": "humanoid", "mass_kg": m.total_mass}})
    return s, m, res
