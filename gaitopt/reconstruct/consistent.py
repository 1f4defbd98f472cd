"""Dynamically consistent reconstruction: coordinates, sole contact forces and body parameters solved together.

Problem
-------
Over all frames ``t = 0..T-1`` of a trial at once, find the coordinates ``q_t`` (T, nq), the force
``f_tc`` (N, world) at every sole contact point ``c`` of every foot (``Model.contacts``) and a few
body parameters ``θ`` that minimise

.. math::  \\frac{1}{σ_m^2}\\Big[\\sum_t\\sum_m w_m |p_m(q_t) - y_{tm}|^2 - g_{in}^T (q - q^{in})
           + \\sum_i λ_i \\sum_t (Δ^2 (q - q^{in})_{t,i})^2\\Big]
           + \\sum ε |f|^2/BW^2 + ε_r |Δf|^2/BW^2 + \\sum_k θ_k^2/σ_k^2

(the marker term and the acceleration weights ``λ_i`` are those of trajectory IK,
:func:`gaitopt.kinematics.solve_trajectory`, for the same cut-off; the acceleration penalty acts on
the *correction* to the input kinematics ``q^in``, which already carry IK's smoothing: the output is
the input plus a correction as smooth as IK's own solution, and exact input kinematics are not
biased by the smoothing).  ``σ_m`` is the sd of a marker of weight 1.  With measured loads it is the trial's own: the
weighted scatter of the input's marker errors about each marker's mean offset (``_marker_noise_sd``; an offset held
over the whole trial is a marker placed elsewhere on the model's segment than on the subject's, not noise), at least
1 mm for a marker of the mean weight.  So a common factor of the IK weights, which IK ignores, changes nothing here
either; with a fixed 1 cm it did (the running trial's IK setup weights average 43, which made its markers 12 times
stiffer than their 35 mm weighted scatter says), and subject01_walk1's trunk yaw, which its shoulder and head markers
(62-78 mm and 35 mm RMS off in IK) hardly hold, turned by 5.7 deg RMS to take up 1-2 N·m of residual moment (4.1 deg
with its scatter, 7.3 mm).  Without plates it stays 1 cm (the sweeps below).  ``g_in`` is the marker term's gradient at the input (``kinematic_prior="input"``, the
default): the input is then a stationary point of the kinematic part, whose Hessian is trajectory IK's (markers plus
smoothing), so the kinematic part is IK's own posterior about its estimate (its Laplace approximation) and only the
dynamics move the coordinates.  Without it (``kinematic_prior="markers"``, the earlier cost) the markers counted twice,
once through ``q^in`` and again as data, and pulled the input towards a less smoothed fit (running, no plates: marker RMS
14.6 -> 14.4 mm, largest coordinate change 1.22 deg RMS, against 14.6 -> 14.6 mm and 0.33 deg), whose
accelerations the forces then followed: per-foot vertical GRF error 13.8 against 11.0 %BW (below).  Subject to

- **the six floating-base (unactuated) rows of the equations of motion at every interior frame**,
  written as the whole-body Newton-Euler balance about the world origin (equivalent to the six
  floating rows of ``M(q)q̈ + C(q,q̇) − τ_g(q) = Σ J_cᵀ f`` by virtual work through the pelvis'
  6×6 Jacobian): ``W_req(q, q̇, q̈; θ) = Σ_c [p_c(q) × f_c ; f_c] + W_plates``, with
  ``q̇``, ``q̈`` the derivatives of the natural interpolating quintic spline through the *same* ``q`` that is
  written out -- the spline OpenSim's inverse dynamics fits to a coordinates file (``GCVSplineSet(5, ...)``, zero
  error variance; :mod:`gaitopt.reconstruct.spline`), so OpenSim's ID tool without low-pass filter on
  ``ik_consistent.mot`` computes exactly the accelerations the solve balanced.  (With central differences of ``q``
  instead, OpenSim's ID on subject01_walk1 found 7.09 N RMS / 50.6 N peak pelvis residual force where gaitopt
  reported 3.19 N / 4.6 N: the interpolating spline's second derivative weighs the highest frequencies up to
  about 2.5 times more than a central difference; ``tests/test_reconstruct_osim.py``.)  The spline's values and
  derivatives at the frames are banded in its B-spline coefficients ``c``; the QP's coordinate unknowns are the
  steps of ``c`` (``q = B₀c`` with the natural end conditions), which keeps every block banded;
- contact forces unilateral and inside a linearised friction cone (4-facet pyramid, ``μ``), and
  zero at points not in contact (they have no variable); each acts at the floor under its sole point
  (``p_c`` above with its height set to the floor's, ``forces_at_floor``), as in the split;
- (as penalties, see below) a point in contact is on the floor (its height within ``floor_tolerance_m`` of its rest height,
  :func:`gaitopt.grf.detect_contacts`) and does not slide (its horizontal displacement between
  consecutive contact frames within ``slide_speed_mps·Δt`` of the floor's own motion, zero
  overground, the belt on a treadmill);
- with measured plates: where a foot stands on a plate, the plate's wrench is the (known) load of
  that foot and the foot's points get no free force; feet off the plates get free point forces
  (hybrid trials);
- coordinate bounds (as trajectory IK); a step larger than ``trust_region`` is scaled down.

Body parameters ``θ``: the **mass scale** ``s`` of every segment (mass and central inertia; total
mass ``s·m₀``; prior: the given or plate-derived mass, sd ``mass_prior_sd``, bounded by
``±mass_bound``) and the **trunk CoM offset** ``δc`` in the trunk (heaviest non-base segment) body
frame (prior 0, sd ``com_prior_sd``, bounded by ``±com_bound_m``), as RRA and AddBiomechanics report
theirs; optionally (``segment_masses``) a **segment scale factor** ``1 + σ_k`` of chosen segments on top
of ``s`` (mass and central inertia ``s·(1 + σ_k)·m₀``; prior 0, sd ``segment_prior_sd``, bounded by
``±segment_bound``).  They are estimated with measured loads only (by default): without plates every contact
force is free and absorbs any change of the masses or the CoM, so that only the force regularisation would
decide them (it pulled the running trial's mass to its bound).  Each is reported with its posterior sd under the
last QP's Hessian and its *prior share* (posterior over prior variance: near 1, the data did not inform it); the
posterior is conditional on the model -- the trunk's fore-aft CoM offset and a fixed plate-to-marker offset both
move the mean horizontal moment, which a walking trial cannot tell apart (subject01_walk1: fore-aft offset 4.8 cm
against its 5 cm bound, posterior sd 0.7 mm), and no plate offset is modelled.  Their effect on the wrench is exact: ``W_req`` is linear in ``s`` and in each segment's
mass and inertia (its column is the segment's own share of ``W_req``), and a CoM shift changes the
trunk's wrench by that of a point mass ``m_tr`` moving with ``R_WB δc`` (by default only its two components
across the trunk's long axis are estimated, as RRA does: ``com_axes``).  On the 1.2 s synthetic trial with
both thighs 20 % too heavy, the thigh factors bring their masses from 12.23 kg to 10.87 / 10.80 kg (true
10.20 kg; the prior keeps the rest; 10.51 / 10.67 kg with central differences and all three CoM components), ``tests/test_reconstruct.py::test_segment_mass_scale_factors_move_the_wrong_segments``.

Method, and why
---------------
A **sparse sequential QP** around the current trajectory.  Each iteration linearises the
equations of motion (the floating-base wrench by finite differences in ``q`` and ``q̇`` and exactly
in ``q̈``, per frame, composed with the spline's banded maps from ``c``, so the Jacobian is block-banded in time; the contact wrench ``p × f`` by its
exact bilinear linearisation; contact-point positions by their Jacobians) and solves one QP for the
step over *all* frames at once.  The QP is reduced exactly to the unknowns it leaves free: the
coordinates' step is the spline's (``dq = B0 dc``), the natural end conditions and the held
coordinates are met by construction (``dc = N z``, :attr:`SplineDerivatives.N`, banded), and the
EOM residual is substituted into its penalty.  What is left (spline coefficients of the free
coordinates, point forces, parameters) has a positive definite Hessian that is banded along the
knots but for the few parameters: a banded Cholesky factorisation (LAPACK) with a dense Schur
complement for the parameters.  The inequalities (friction-pyramid facets, coordinate and parameter bounds) are met by
an active set: a held facet by construction (the point's force on the facet's null space, which keeps the band; a new
factorisation per facet set), held bounds through a Schur complement on the same factorisation; points that would pull
are released from contact.  Which constraints are held -- the QP's exact minimum -- is found by a **primal-dual
interior-point method** (Mehrotra's predictor-corrector, Nocedal & Wright 2006, sec. 16.6; :func:`_interior_point`)
followed by a **crossover** to the held set it identifies.  The interior point treats every facet and bound at once
through its barrier, so a QP takes a few tens of iterations however many thousand facets change; each iteration is one
banded Cholesky factorisation of ``H + Cᵀ diag(λ/s) C`` in the same band order (a facet's row touches its own point's
force only, a bound's row the spline coefficients of its frame: the band does not widen); it cannot cycle, starts from
any point, and its duality gap bounds its cost's excess over the minimum.  It stops at a gap of ``IPM_GAP ·
STATIONARITY`` (1e-5 in ½χ²).  Its held set (the constraints whose multiplier exceeds their slack) is then solved as
equalities -- held facets by construction (the point's force on the facet's null space, which keeps the band), held
bounds through a Schur complement on the same factorisation -- and checked: every constraint met and every multiplier of
its sign is the KKT certificate of the convex QP's minimum (the QP *settled*, exactly).  Where that check fails (a
degenerate facet the gap leaves undecided) up to ``IPM_CROSSOVER_ROUNDS`` rounds of the primal-dual active-set rule
(Hintermüller, Ito & Kunisch 2003: add every violated constraint, else drop every wrong-signed multiplier) go on from
there, and failing those the interior point's own answer (forces projected into their pyramids) stands, settled within
its gap.  Each QP first solves the previous QP's held facets (kept while the contact set does not change): if they
satisfy the check the interior point is skipped (one factorisation near convergence).  The QP's answer is the best
feasible point seen (the *incumbent*, from the current point: each round moves it to the exact minimum of the QP's
cost on the segment towards that round's minimiser with its forces projected; both ends feasible, so is the segment),
so never worse in the model than the current point.  Without the multiplier check a point held at zero force by a
first solve (all four facets, e.g. at the end of a stance where the unconstrained step pulled) stayed unloaded though
the optimum loads it, and the stance ended early (running trial without plates: median per-foot vertical / AP / ML GRF
error 26.6 / 18.5 / 10.3 %BW without the check, 20.8 / 10.9 / 7.2 with it).

Measured, with plates (``gaitopt run FILE --consistent --no-replay``; QP = one SQP iteration's): on
``c3d/edge/TYPE-3.c3d`` (340 frames, 831-846 point forces, 11,500 inequalities, half-bandwidth 264) the interior point
takes 13-28 iterations, about 0.13 s each on an idle core, and its held set (2,120-2,210 constraints) settles at the
first check on every QP; on ``c3d/edge/Eb015pi.c3d`` 20-29 iterations, settled after 1-2 checks.  The scheme before it,
the primal-dual active-set rule from the previous held set with safeguards (a held set that repeats halved the changes
per round, down to one; after 40 rounds only adds; the incumbent as the answer), cycled on both: on TYPE-3 the first six
QPs did not settle (840-1,950 held friction facets wrong-signed at every feasible round), and on the path the exact
QPs take it needed 18-24 factorisations where it settled; Eb015pi's QPs never settled (each ended by adding only, 41-45 rounds).  TYPE-3 ran 20 SQP iterations in
43 s against 72 s (every QP settled now; the iteration ends at 15,946 instead of 14,905 by another path, still not
stationary at 20: predicted decrease 0.07, 22 iterations reach the stationarity test); Eb015pi converged in 8 instead
of 10 iterations, 27 instead of 100 s, its stationarity now certified.  On the small QP of
``tests/test_reconstruct.py::test_qp_reaches_its_minimum_where_the_primal_dual_active_set_cycles`` the earlier scheme
stopped unsettled after 41-42 rounds 0.02-4.5 % above OSQP's minimum; the interior point settles on it in two solves.
Tried and not adopted: always the primal-dual rule (above: it cycles on a coupled Hessian, the EOM's); a primal active
set with feasible iterates, stepping to the first blocking facet or along the Euclidean projection of the step onto the
pyramids (with or without a projected-gradient Cauchy point per round, Moré & Toraldo 1991): on the 1.2 s synthetic walk
without plates no QP settled in 100 rounds (the blocking steps were 1e-9-1e-3 of the way, the projected ones 0.05-25 %:
the EOM couple the points' forces, which a per-point projection ignores).  OSQP was tried first: on the 1.2 s synthetic trial it needed 7,000–14,000 ADMM
iterations (about 20 s) per QP and stopped at its iteration limit with the contact constraints
hard.  Warm-started from the current point on the reduced QP as the interior point gets it (TYPE-3's 11th QP; the
interior point: 15 iterations, 1.6 s, within 1e-5 of the minimum) OSQP 1.1 stood 25.6 / 22.9 / 16.9 above the minimum
(½χ²) after 1,000 / 5,000 / 20,000 iterations (2.8 / 14.9 / 38 s, ``eps_abs`` 1e-12), and with its default tolerances,
relative to a cost of 8.5e8, it declared the current point's neighbourhood solved at 25 iterations, 26.6 above; its
polish failed from there and from the minimum itself.  Drake's ``MathematicalProgram`` with SNOPT/IPOPT would treat the banded problem as a generic
sparse NLP.  A saddle-point KKT factorisation of the unreduced QP (SuperLU, symmetric ordering, one
per active set) took 0.45 s against 0.135 s for the three-frame stencil of central differences on
the synthetic trial, and about 0.25 s per active set on the running trial; the banded Cholesky
takes about 0.03 s there (half-bandwidth ~240; ``studies/consistency_study.py``).  The wrench
Jacobians are taken frame by frame on one Drake context (positions set once for all velocity
perturbations, exact in ``q̈`` through the mass matrix).

On hybrid trials (a foot off the plates gets free point forces) the cost is the friction pyramid's active set, not the
model: every change of the held facets is a new banded factorisation, and on the shared C3D walking trials with the
shipped humanoid a QP took 25-63 of them (one per QP on subject01_walk1, whose feet are always on plates: about 10 ms
per frame and iteration against about 45 ms on gait-pig and PiG_Motion3_FF, both models 23 coordinates and 5 sole
points per foot).  The facets' null spaces and multiplier checks are computed once per facet subset and the banded
factor is filled from the sparse entries directly (gait-pig 21.3 -> 13.9 s, bit-identical).  Starting each QP's active
set from the previous QP's facets (kept by point and frame across contact changes) halved gait-pig's factorisations
(86 -> 44) but took Vicon_analysis from 7 to 18 SQP iterations (91 -> 827 s): not done.  With the interior point
(``studies/consistency_study.py --c3d --skip-main``, per trial the SQP iterations and the solve's wall time; the with-plates
rows' residuals, marker RMS, coordinate change and targets unchanged, mass and trunk CoM within 0.1 kg / 1 mm):
PiG_Motion3_FF 4 iterations, 41-44 factorisations per QP -> 1-3 held-set solves plus 13-24 interior-point iterations,
13.3-15.9 -> 5.4-5.8 s; gait-pig 5, 2-32 -> 2-3 plus 9-20, 4.1-5.8 -> 2.6-2.7 s; Vicon_analysis 6, 1-41 -> 1-3 plus
0-27, 26.5-35.4 -> 19.9-20.5 s (two runs each).  Without plates (``--no-plates``) every per-foot GRF and residual row is
unchanged, the free mode's solves as fast or faster (Vicon_analysis 25.0 -> 16.1 s).  The interior point's factorisation has
every point's three force components (no facet eliminated), so one of its iterations costs more than a held-set solve;
it is run only when the previous held set does not settle.

Deviations from exact constraints, and why: the floating-base rows carry a residual penalised with
sd ``eom_sd_bw`` (0.1 % BW; an end frame or a plate artefact would otherwise make the QP infeasible
or force huge steps), and "on the floor, not sliding" are penalties with sd ``floor_tolerance_m``
and ``slide_speed_mps·Δt`` (hard, they made the QP infeasible on the synthetic trial, whose
detected rest heights are not those of one rigid flat foot).  Both are reported, not hidden.  Those sds are for a
point really at rest; the detection's hysteresis also admits points that move (up to its ``height_off`` above rest and
``speed_off``: a heel rising as the foot rolls over the toe, a toe still coming down), and holding them to 5 mm and
0.05 m/s dragged the kinematics: on the 1.2 s synthetic walk (exact kinematics) the largest coordinate change was
2.55 deg RMS and the total vertical force 3.47 %BW RMS off the truth.  So each point-frame's sd is at least what the
input kinematics show there (``soften_contact_penalties``): its height offset from rest, its displacement per frame
relative to the floor.  A point at rest keeps the stated tolerances; a moving one is not pulled much further than the
data put it (its penalty is about one sd at the input).  Measured (no plates; per-foot vertical / AP / ML %BW and CoP
mm, median over plate windows): synthetic walk vs truth, total vertical 3.47 -> 2.00 %BW, per-foot vertical
5.73/5.72 -> 5.21/5.37, largest coordinate change 2.55 -> 0.87 deg RMS; running 15.4/9.6/7.7/45.7 -> 14.0/8.5/5.7/46.0
(the split: 8.9/8.3/3.9/44.6); subject01_walk1 6.9/3.8/2.4/29.8 -> 6.1/3.0/2.1/28.9 (split 5.8/3.9/1.6/30.7).

Without plates, with the four defaults of this version (softened contact penalties, ``kinematic_prior="input"``,
``rate_ends``, ``forces_at_floor``; ``studies/consistency_study.py --no-plates`` scoring, median per-foot vertical / AP /
ML %BW, CoP mm, worst vertical window): running 11.0/7.9/4.6/42.5, worst 12.8 (the split 8.9/8.3/3.9/44.6, worst 10.3;
before these changes 15.4/9.6/7.7/45.7); subject01_walk1 3.9/4.3/1.6/32.8, worst 19.9 (split 5.8/3.9/1.6/30.7, worst
18.7; before 6.9/3.8/2.4/29.8); the 1.2 s synthetic walk against its truth, per-foot vertical 4.42/4.63 %BW RMS, total
vertical 1.34 %BW (the split, exact matching: 2.09/2.09 and 0.01; before 5.73/5.72 and 3.47).  Forces at the floor
rather than at the sole points (``forces_at_floor``) moved running from 11.0/8.1/4.7/43.3 and subject01 from
3.9/4.6/1.6/32.1.  The running trial's remaining
gap is late stance (last 3-5 frames before toe-off, 100-200 N below the plates, the split within 65 N): its three
active toe points reach the friction pyramid's lateral facets with opposite signs (a couple the yaw moment of the
kinematics asks for).  An added sd of 0.3-1 %BW·m on the yaw moment did not close it (11.1-11.4 %BW); neither did
``mu=1`` (14.2 vs 14.0 %BW before the last two changes) nor an sd of 2 cm on the sole's CoP propagated to the
moment (14.8 vs 14.0).
Without measured loads the body parameters are not estimated (the free forces would absorb them), so the generic
model's segment masses and trunk CoM keep their prior uncertainty, which nothing in the data corrects: there the
residual's covariance per frame is ``eom_sd² I + Σ_k σ_k² w_k w_kᵀ`` (``w_k`` the wrench's derivative with respect
to each body's own mass scale, sd ``segment_prior_sd``, and to the trunk CoM offset, sd ``com_prior_sd`` per axis, at
the input kinematics).  Held to 0.1 % BW instead, a correction of about 1 mm at high frequency carried the model's
error into the forces: on the running trial without plates the median per-foot vertical GRF error against the plates
was 20.8 %BW with the 0.1 % BW sd and 15.4 %BW with the propagated prior (the split: 8.8 %BW; marker RMS 14.6 -> 14.4 mm,
largest coordinate change 1.4 deg RMS, pelvis translations at most 1.2 mm RMS; ``studies/consistency_study.py --no-plates``).

On the trials not tuned on (``studies/consistency_study.py --c3d --no-plates``: the shared C3D walks with their plates
hidden, median per-foot vertical %BW / worst window) the solve without plates (before ``jerk_rolloff``, below) is worse
than the split on every one:
PiG_Motion3_FF 11.8/13.3 (split 6.2/6.7), gait-pig 15.6/18.6 (9.7/13.0), Vicon_analysis 13.3/13.3 (5.2/5.3); pooled
over their 8 windows 12.9 %BW against the split's 5.9.  It loses in double support (gait-pig: the trailing foot keeps
up to 260 N more than its plate until it leaves; Vicon_analysis: the leading foot up to 250 N below its plate, loading
late) and at contact changes, where its total force has
60-120 N dips and spikes its input's wrench does not have (Vicon_analysis, the frame after the trailing foot leaves:
555 N against 668 N required by the input and 680 N on the plate).  The 1.2 s synthetic walk, exact kinematics, shows
the mechanism without noise: per-foot vertical 5.07/5.54 %BW RMS against the truth; with the kinematics frozen
(``marker_sd_m=1e-4``) 2.25/2.37 (the split with exact matching: 2.09/2.09, above).  The kinematic prior penalises the correction's
acceleration at the IK's cut-off, which makes a correction near and above the cut-off cost the same per newton of
force at every frequency: the solve buys the force prior's preferred share and smoothness with sub-degree corrections
there (largest coordinate change 0.87 deg RMS on exact kinematics); ``cutoff_hz=3`` gives 2.68/2.89, ``cutoff_hz=20``
10.1/11.5.  Hence, without plates, the correction's prior rolls off above the IK's cut-off (``jerk_rolloff``, a jerk term
with the same corner; the numbers before it above): per-foot vertical / worst window / AP / ML %BW / CoP mm, running
11.0/12.8/7.9/4.6/42.5 -> 9.6/11.4/7.3/4.3/44.2, subject01_walk1 3.9/19.9/4.4/1.2/32.8 -> 4.1/19.7/4.4/1.2/32.8,
PiG_Motion3_FF 11.8/13.3/4.1/1.9/45.2 -> 10.6/12.1/3.8/1.7/43.4, gait-pig 15.6/18.6/5.4/1.8/37.9 ->
15.6/18.7/5.2/1.7/39.0, Vicon_analysis 13.3/13.3/3.9/2.0/17.7 -> 12.6/12.9/3.7/1.6/17.3 (held-out pooled 12.9 -> 12.3;
the split 5.9), the synthetic walk 5.07/5.54 -> 4.27/4.58; with the corner at half the cut-off running 9.1, PiG 9.2,
Vicon 12.0 but subject01 4.5, at twice it 10.9 / 11.4 / 13.2 / 4.0 (not chosen: the corner is the IK's own).  Tried
before it on the five trials with plates hidden and not adopted, each better on the held-out walks and worse on
subject01_walk1 or running (median vertical %BW, subject01 / running / PiG_Motion3_FF / gait-pig / Vicon_analysis; the
default 3.9 / 11.0 / 11.8 / 15.6 / 13.3): the correction's cut-off at half the IK's 6.1 / 11.6 / 9.9 / 14.2 / 11.2; the
point-force rate prior's sd from the data (the RMS rate of the required total force, 2.2-3.4 BW/s walking, 24 running,
against 31.6 BW/s; contacts cut by the trial's ends kept at the default, without which subject01's first window went
from 19.9 to 55 %BW) 5.7 / 10.6 / 7.1 / 12.0 / 7.9, but 8.9/8.4 against 5.07/5.54 on the synthetic truth; an extra pure
couple sd on the EOM's moment rows (0.3 BW·m on all three: gait-pig 10.4; on any one axis Vicon_analysis unchanged;
with 0.3 BW on the force rows too, Vicon_analysis 6.4 -- a residual the size of the wrench, not a noise level); the
segment-mass prior conditioned on the known total mass (gait-pig 15.6, running 11.7).  None closes the gap on
gait-pig: the contact penalties loosened (at best 14.0; Vicon_analysis 12.4), ``mu=1`` (15.6), ``marker_sd_m`` 5 mm
or 2 cm (15.2 / 18.1), contacts not kept by their load (17.4); ``release_rising=True`` leaves the synthetic walk
unchanged.

How stiff the kinematics should be without plates (round two; not adopted).  The physics argument for freezing them
(without plates the forces carry no information about the kinematics that the markers lack) was measured with the
kinematic stiffness swept (``marker_sd_m``; ``studies/consistency_study.py --c3d --no-plates --skip-main
--no-plate-options '{"marker_sd_m": ...}'``), median per-foot vertical %BW / worst window: subject01_walk1,
running, PiG_Motion3_FF, gait-pig, Vicon_analysis, held-out pooled, and the 1.2 s synthetic walk against its truth
(per foot, after the generator's change on main):

- the split: 5.8/18.7, 8.9/10.3, 6.2/6.7, 9.7/13.0, 5.2/5.3, 5.9/13.0; synthetic 1.43/1.43;
- 1 cm (default): 4.1/19.7, 9.6/11.4, 10.6/12.1, 15.6/18.7, 12.6/12.9, 12.3/18.7; synthetic 3.37/3.68;
- 3 mm: 6.3/17.8, 8.5/9.0, 11.3/11.9, 15.9/16.6, 10.7/11.2, 11.3/16.6; synthetic 1.72/1.95;
- 1 mm: 6.4/17.2, 13.7/17.6, 11.9/12.2, 16.2/16.2, 9.2/9.4, 11.8/16.2; synthetic 1.57/1.76;
- 0.1 mm (frozen: largest coordinate change <= 0.01 deg RMS; 1e-5 and 1e-6 give the same forces): 6.3/16.4,
  14.2/18.0, 13.7/14.2, 15.4/15.8, 6.7/7.1, 13.7/15.8; synthetic 1.60/1.78.

Frozen kinematics beat the default on the synthetic walk and Vicon_analysis (gait-pig by 0.2 %BW) and lose to it on
running, PiG_Motion3_FF and subject01_walk1's median: no stiffness beats the split on every trial, so the default stays.  The cause is not
``q̈`` (the spline's ``q̈`` of the input and the IK's own give required forces within 0.7 %BW RMS on running, 0.2 on
the walks): with the kinematics frozen the sole points cannot produce the input's moment about the CoM at every
frame, and the equally stiff force and moment rows trade force for it (frozen, the total force misses the input's
required force by 9.2 %BW RMS vertical on PiG_Motion3_FF, 15.1 on running; gait-pig with the propagated parameter
prior removed does not converge: forces outside the friction cones).  A diagnostic, not an option: frozen
kinematics, force rows at sd 0.3 %BW and moment rows at 0.1 BW·m (the moment nearly free, so the force prior alone
shares the load) gave 6.4/17.6, 10.4/11.5, 7.2/7.5, 11.4/14.9, 5.2/5.5, pooled 7.0/14.9 (synthetic 1.93/2.13; moment
sd 0.03 BW·m: PiG_Motion3_FF 10.4, gait-pig 13.1), with the default kinematics 4.0/19.8, 10.8/14.3, 7.1/8.1,
11.9/15.7, 6.8/6.9, pooled 7.0/15.7: the kinematics' moment about the CoM, not the kinematic corrections, is what
misleads the share between the feet on the held-out walks, and the split, whose least-squares fit lets the force
yield to that moment, still does as well (Vicon_analysis) or better on every real trial but subject01_walk1's median.
Both feet's total vertical force in that diagnostic (frames where every foot in contact is on a plate, RMS against the
plates, %BW): it equals the input's required force (0.0-0.2 off on the walks), which is as good as the split's
total there (PiG_Motion3_FF 5.3 vs 5.4, gait-pig 10.3 vs 9.8, Vicon_analysis 4.4 vs 4.5, subject01_walk1 3.1 vs 3.1),
while the default's corrections move it 2.7-4.3 %BW off the input's on the three held-out walks and make it worse
there (6.8, 11.1, 6.0; subject01_walk1 0.5 off, 3.0).  On the
running trial the input's own required force is 10.7 off the plates, the split's (which departs from it by 4.9 through
its smoothness prior) 9.0, the default's corrections 9.7, frozen 10.5: there the kinematic corrections help.

The moment rows' weighting without plates (round three; not adopted).  The per-frame tolerance
(:func:`_unestimated_parameter_weight`) was then expressed about the world origin, as the rows are: ``Σ_t = eom_sd² I +
G_t G_tᵀ``.  Its parameter part is the exact linear propagation of the priors (``G`` the wrench's derivatives about
the origin), so it is frame-covariant: about the CoM it is ``X Σ Xᵀ`` with ``X`` the fixed change of moment point,
the same quadratic form.  Only the isotropic ``eom_sd² I`` is frame-dependent (since session 15 it is taken about
the floor under the pelvis, :func:`_moment_point_change`, with and without plates), and it is negligible here: about the CoM the
sds are horizontal moment 0.8-1.4 %BW·m, yaw 0.12-0.2, horizontal force 0.13-1.4 %BW, vertical force 4.4-6.6 %BW
(1.2 s synthetic walk); only the smallest eigen-directions are at the base term's own level (sd about 0.1 %).
Taken about the whole-body CoM instead (sd ``eom_sd_bw`` on the force and ``eom_sd_bw`` × 1 m, or × the foot's point
spread as the split scales its moments, on the moment) every row is unchanged within 0.1 %BW.  The tolerance is not
right about the total mass: independent 10 % segment factors imply a total-mass sd of 5.5 % (hence the vertical
sd), while the mass is given to 2 %; conditioned on it (redistribution only, ``Σ_k m_k σ_k = 0``, plus the mass
prior) the vertical sd is 1.8-2.4 %BW and the walks are unchanged (within 0.1), running worse (9.6 -> 10.2 %BW).
The lever is the horizontal moment about the CoM (median per-foot vertical %BW / worst window, subject01_walk1,
running, PiG_Motion3_FF, gait-pig, Vicon_analysis; default 4.1/19.7, 9.6/11.4, 10.6/12.1, 15.6/18.7, 12.6/12.9;
the split 5.8/18.7, 8.9/10.3, 6.2/6.7, 9.7/13.0, 5.2/5.3): its sd about the CoM raised to 0.1 BW·m gives
4.0/19.8, 9.6/11.8, 7.1/8.1, 11.8/15.5, 6.9/6.9 but running AP / ML 7.3/4.3 -> 9.1/7.4 %BW and the synthetic walk
3.37/3.68 -> 3.74/4.04 (the yaw moment alone at 0.1: the walks within 0.1, running 9.7/12.1, synthetic
3.24/3.56); no prior on the model's parameters reaches 0.1 BW·m.  From the data: the input wrench's ZMP lies
outside the hull of the sole points in contact by ``F_z·d`` RMS 0.045, 0.050, 0.018 BW·m on PiG_Motion3_FF,
gait-pig, Vicon_analysis, 0.007 on subject01_walk1 and 0.085 on running (a lower bound of the moment's error: the
true CoP is inside).  As each frame's sd of the horizontal moment (at
least ``eom_sd_bw``, as ``soften_contact_penalties`` does for the contact penalties): 4.1/19.7, 10.0/12.3, 7.9/8.8,
13.6/16.9, 10.4/10.5, synthetic unchanged, running AP / ML 9.1/7.2; the gain is in single support (applied in
double support only: 10.0/10.7, 15.3/18.3, 12.6/12.9, running and subject01_walk1 unchanged); on running (single
support only) the loosened moment takes away kinematic corrections that help there (largest coordinate change
0.33 -> 0.15 deg RMS).  Mixed, so the tolerance stays as it is.  Measured with a script over the study's own
functions (``_trial``, ``C3D_TRIALS``, the same ``run`` calls, ``grf_vs_plates``) and module-level switches in the
weight, not committed; its default and split rows reproduce the study's.

The split's per-foot loads as the solve's loads (round four; ``no_plate_loads="split"``, the default without measured
loads since session 9, see round five below).
Without plates the forces carry no information the markers lack, and the split is the best per-foot estimate from the
kinematics, so its loads (force, CoP, free moment; the pipeline's ``grf_estimated``) take the role the plates have with
plates: every foot's known load at every frame, no point-force variables.  A foot the solve's detection puts in contact
while the split leaves it unloaded carries no load (the split decided it; free forces there would bring back the free
mode), and a foot the split loads while the solve's re-detection lifts it keeps its load at the split's CoP (both are
counted in ``info["split_contacts"]``: 0-6 frames per trial).  The body parameters stay at the model's: the split's
total force comes from the same model's mass, so estimating the mass from it would be circular.  The EOM sd is the
with-plates one (0.1 % BW).  With every load known the QP is the Gauss-Newton model of one nonlinear least-squares cost
(``_Merit``): its step is backtracked until that cost decreases and the wrench is linearised afresh at every
iteration (``_Settings.fresh_jacobians``), and up to 60 iterations are allowed.  Per-foot loads equal the split's by
construction.  Measured (``studies/consistency_study.py --c3d --no-plates --skip-main``, machine loaded by a test run;
residual force RMS %BW before (IK + split) -> after (peak % of the peak external force), moment RMS % of 1 m x peak
external force, marker RMS mm, largest coordinate RMS change, iterations, solve s): subject01_walk1 1.90 -> 0.25 (0.41),
0.18 -> 0.24, 22.0 -> 22.5, 1.66 deg, 4, 4.3 s (OpenSim's ID without filter on the written files 1.81 N / 2.13 N·m RMS,
gaitopt 1.81 / 2.13); running 19.29 -> 1.21 (0.67), 1.88 -> 0.31, 14.6 -> 15.4, 2.02 deg, 4, 6.5 s (OpenSim 8.74 N /
6.50 N·m, gaitopt 8.62 / 6.46): above the 1 %BW target -- a smooth residual, near zero at the window's ends and largest
in the flight phase (1.9 %BW, about (-9.6, 4.2, -9.0) N), not at the contact changes: with the split's zero load in
flight the CoM must fall at g, which the IK's smoothed CoM does not, and the missing impulse would need a correction of
the CoM over the whole window that the markers resist; PiG_Motion3_FF 6.25 -> 0.25 (0.33), 0.62 -> 0.19, 6.6 -> 9.6,
2.14 deg, 5, 5.3 s; gait-pig 6.84 -> 0.04 (0.05), 0.67 -> 0.07, 4.5 -> 7.2, 8.20 deg, 37, 21.9 s: the right
subtalar angle turns by up to 46-49 deg at mid-swing (0.84 s, 1.8 s), the RTOE marker 48 mm off its IK fit of 1.5 mm
(the swing foot, which one toe marker sees, made a lever for the wrench the split does not match; the mean marker RMS
hides it); Vicon_analysis 3.24 -> 0.23 (0.26), 0.25 -> 0.17, 4.4 -> 6.5, 2.35 deg, 44, 36.4 s.  With the with-plates
iteration (no line search, Jacobians kept below ``RELINEARISE_STEP``, 20 iterations) the first three give the same
numbers, and gait-pig and Vicon_analysis do not converge (Vicon_analysis: a growing ±0.1 rad 2-cycle of the first
frame's hip and lumbar rotations; with the line search alone the iteration is monotone but still unconverged after 60).
The 1.2 s synthetic walk: per-foot vertical 1.44/1.44 %BW RMS against the truth (the split's; free mode 3.41/3.69),
residual force 0.07 %BW RMS (0.15 peak), moment 1.31 N·m RMS against 5.92 with the input kinematics, marker RMS 0 -> 2.7
mm, 1.06 deg.  With the EOM sd at 0.3 % BW (a sensitivity run chosen after seeing these trials, so not adopted; before
the fresh Jacobians and 60 iterations) every walk converges within the limits (subject01_walk1 0.35 %BW, 1.05 deg;
PiG_Motion3_FF 0.43, 1.08; gait-pig 0.58, +3.0 mm, 2.29; Vicon_analysis 0.64, +2.0 mm, 1.89) but running goes to
2.71 %BW.  The mode fails a limit on the shared trials either way (at 0.1 % BW running's force residual and gait-pig's
coordinate change), so ``"free"`` stayed the default then.

Round five (session 9): ``"split"`` is the default without measured loads.  The limits the split mode misses above are
the issue's *with-plates* targets (residual force, coordinate change); without plates the issue's target is the per-foot
GRF against the plates, "no worse than today's split on any shared trial", which the split mode meets by construction
(its loads are the split's) and the free mode misses on five of the six trials it was measured on.  Re-measured on
main at f7f917a (``python studies/consistency_study.py --out DIR --c3d --no-plates --no-rra
--skip-main``; median / worst per-foot vertical %BW over the plate windows, free -> split): subject01_walk1 4.1/19.7 ->
5.8/18.7 (the one median the free mode wins), running 9.6/11.4 -> 8.9/10.3, PiG_Motion3_FF 10.6/12.1 -> 6.2/6.7,
gait-pig 15.6/18.7 -> 9.7/13.0, Vicon_analysis 12.6/12.9 -> 5.2/5.3; the 8 held-out windows pooled 12.3/18.7 ->
5.9/13.0, AP 3.8 -> 3.3, CoP 32.4 -> 33.1 mm; the synthetic walk against its truth 3.41/3.69 -> 1.44/1.44 %BW RMS.  The
price: the kinematics move more to balance loads they did not produce (marker RMS +0.5 to +3.0 mm, largest coordinate
change 1.7-2.4 deg, gait-pig 8.2 deg: its right subtalar angle at mid-swing, which the far-from-kinematics warning
names), running keeps 1.21 %BW of residual force (the free mode 3.98), and the solve takes more iterations (gait-pig 30,
Vicon_analysis 46: 6.5 and 38.9 s against 1.7 and 14.9).  ``no_plate_loads="free"`` remains for a study of the free
forces.

Round six (session 9): why the split mode's solve is slow, and a second-order correction.  Measured on
Vicon_analysis (46 iterations, 38.9-42.3 s) with each ``_Merit`` term's predicted (Gauss-Newton) and true change along
the QP's step: in iterations 6-21, backtracked to 1/8-1/2, the markers', smoothness' and contact terms are predicted
within 0.1 % (iteration 9, full step, largest coordinate change 0.046 rad: markers 605.5 vs 605.4, contact -26.8 vs
-26.0), the EOM term is not (+3,014 predicted, -135,205 true; at 1/8 of the step 516 vs 300).  Splitting the EOM
residual's nonlinear remainder at the full step (10.2 sds RMS per row) by argument: ``q`` alone 0.17, ``q̇`` alone 0.06,
``q̈`` alone 0 (exact), the cross term of ``q`` and ``q̈`` 10.18 -- the bilinear ``∂M/∂q·dq·dq̈`` the linearisation
drops.  It is large because the step has frame-alternating components the spline's ``q̈`` amplifies by about
``π²/Δt²`` (pelvis_rotation: ``dq`` 0.026 rad, ``dq̈`` +-230 rad/s² on alternate frames), which trajectory IK's ``Δ²``
prior penalises (4/π²)² = 0.16 times as much as the dynamics see them; consecutive QP steps were the same step
(cosine 0.999 at 7-12), an eighth of it taken each time.  Hence, with every load known (the split mode: no point
forces, no parameters), a first step whose true decrease is below 3/4 of the model's gets a **second-order
correction** (Nocedal & Wright 2006, sec. 18.3; Transtrum & Sethna 2012's geodesic acceleration): the remainder ``b``
of the EOM residual at the step is cancelled in the least-squares sense of the same QP (its answer for residual ``b``
without gradient, ``p_c``) and the curve ``x + s p + s² p_c`` is searched at s = 1, 1/2, 1/4, 1/8 (accepted at a
quarter of the model's decrease for ``s p``, else the best below the plain step's cost; else the plain line search;
``info["history"]``'s ``corrected`` says which iterations took it); the stationarity tests are unchanged.  ``python studies/consistency_study.py --out DIR --c3d --no-plates --no-rra
--skip-main``, split mode, before -> after: Vicon_analysis 46 -> 39 iterations, 42.3 -> 33.8 s (37.6 -> 32.8 s CPU
in a separate run; cost 7,629 at iteration 12, where the plain line search stood at 7,974 at iteration 22), gait-pig
30 -> 29 (5.5-6.3 -> 5.9-6.5 s CPU over two runs: equal within the noise), the other three unchanged; every residual,
marker RMS, coordinate change and GRF column identical at the table's precision, every with-plates and free-mode row
identical but times (the correction is not used there).  Tried and not adopted (Vicon_analysis unless named):
Levenberg-Marquardt damping in the metric of the correction's acceleration prior, raised tenfold until the full step is good -- the model then predicts
every step (ratios about 1) but the damped steps are short, 55 iterations, 53 s; the correction on every step (40, 41
s); doubling a full step whose true decrease exceeds the model's (never lower at t = 2); Aitken extrapolation of
consecutive parallel full steps (never lower); keeping the wrench Jacobians after full steps below 2e-3 rad (the
stale QPs predict 0.01-1 where fresh ones predict 2-10: the Jacobian changes with such steps, the large-residual term
below; 49 iterations, 36 s); the bilinear term's exact Hessian ``Σ (W r)_i ∂²r_i/∂q∂q̈`` added to the
Gauss-Newton one (indefinite at every iteration); the acceleration prior on the spline's ``q̈`` instead of ``Δ²``, or
``jerk_rolloff`` (both forbid the alternating corrections): 5 iterations, 3.8-4.5 s, but marker RMS 6.5 -> 9.3 mm,
largest coordinate change 2.35 -> 2.76 deg, residual force 0.23 -> 0.55 %BW, and gait-pig does not converge in 60
(subtalar 7.0-7.6 deg RMS).  The last ~25 iterations (7,488 -> 7,202 from iteration 13) are Gauss-Newton's linear
convergence (rate about 0.85, consecutive steps nearly parallel, most predicted within a factor 2) and cannot be cut by a
principled test: each step's predicted decrease of 1-25 is sqrt(2·1..25) = 1.4-7 posterior sds in the QP Hessian's
metric; hip_rotation_l at 3.94 s, where the steps are largest (about 0.06 deg each), has a marginal posterior sd of
0.90 deg (0.95 from the markers and prior alone) and moves 0.73 deg RMS (2.5 deg at most) from iteration 12 to the
end, while the marker RMS goes 6.74 -> 6.48 mm and the residual force 0.248 -> 0.230 %BW; the full-step test
(``tolerance``) still ends about 0.03 deg RMS per three iterations short of the fixed point.  gait-pig's subtalar lever
has no prior in the data: RTOE is the only marker the right subtalar moves (information 0.0093 m²/rad² at every frame,
well above ``UNOBSERVED_INFORMATION``), its IK posterior sd at 0.88 s is 5.2 deg (3.7 with the EOM) and the solve turns
it by 39.7 deg (7.7 prior sds) against a wrench the split's loads do not match at 0.1 %BW; the model's subtalar range
is +-90 deg -- a physiological range in the model would be the bound, not a change of this solve.  Measured with
scripts over the study's own trials (``C3D_TRIALS``, the same ``run`` calls) and module switches, not committed.

A foot partly beside its plate (session 9).  A foot loaded on a plate whose sole points reach beyond the loaded plates'
outlines (more than :data:`gaitopt.grf.measured.BESIDE_PLATE_MARGIN_M`, at the input kinematics: its heel behind the
plate's edge) has the plate's load as known and free point forces at the points off the plates (``_PlateLoads.
point_on_plate``): the plate reads only the part of the load over it.  Before, the whole foot took the plate's load as
its own and no motion near the markers balanced it: ``c3d/edge/TYPE-3.c3d`` (right heel up to 138 mm behind plate 2 in
48 frames, left 25 mm in 33; :func:`gaitopt.pipeline.feet_beside_plates`) ended unconverged after 20 iterations (43 s);
now it converges in 10 (21.7 s, ``gaitopt run TYPE-3.c3d --consistent``): residual force 22.9 -> 0.23 %BW RMS, moment
4.8 -> 0.11 % of 1 m x peak external force, but marker RMS 7.7 -> 13.4 mm, largest coordinate change 8.3 deg RMS and the
mass 65.0 -> 71.3 kg (the far-from-kinematics warning names them; the file's left forefoot rests 84-109 mm above the
floor, a calibration that does not fit its labels).  ``walking2.c3d`` (left heel up to 108 mm behind plate 2)
converged before as well (4 iterations, residual force 0.06 %BW, marker RMS +1.1 mm, 1.5 deg, mass 60.1 -> 65.2 kg)
and now in 3 (0.03 %BW, +0.3 mm, 1.1 deg, 66.3 kg).  Trials whose feet lie over their
plates get the same point forces as before: ``studies/consistency_study.py --c3d --trials --skip-main`` rows identical
but solve times; plates without an outline (OpenSim files) are taken to cover the foot.

Contact timing is decided with the solve by **iterating detection and solve** (an active-set outer
loop) rather than relaxing complementarity: a complementarity constraint ``f·gap = 0`` is
non-convex and would break the convexity of every QP (OSQP could no longer certify a step or an
infeasibility).  After each QP the sole points are classified again from the new kinematics
(height and speed, :func:`gaitopt.grf.detect_contacts`) together with the forces: a point that
carries load stays on the floor; a point the kinematics lift off loses its force variable.  The
iteration has converged when the contact set no longer changes at a stationary point (below); the nonlinear equations of motion are re-evaluated exactly (not linearised) after every step and
their residual is reported per iteration (``info["history"]``) and in ``joint_loads``.

Convergence and failure
-----------------------
Globalisation.  Each QP is the Gauss-Newton model, around the current point, of one true objective: the QP's own cost
terms evaluated without linearisation (markers, the correction's smoothness and the input's marker gradient, force and
parameter priors, the nonlinear EOM residual under its weight, the contact penalties at the new sole-point positions;
``_Merit``; all ½·χ², the negative log posterior up to a constant), for the iteration's contact set.  The step is
shortened until that objective decreases by at least ``ARMIJO`` (1e-4) of the decrease the QP predicts for it
(backtracking, halving; Nocedal & Wright 2006, ch. 3 and 18): first the trust-region-scaled step as before (coordinates
and parameters scaled, forces at the QP's), then points on the segment from the current point to the QP's answer
(feasible: both ends are, the constraints are convex), starting from the model's own minimiser on that segment.  That
minimiser is the QP's answer when the QP is solved exactly.  The earlier active set of the friction facets did not
always get there (its multiplier check was cut at 10 rounds): on ``c3d/edge/Eb015pi.c3d`` every QP stopped at the cut
(3,600-4,100 held facets, 2,000-4,800 dropped and re-added, 45-73 coordinate bounds held), and from its 7th iteration
the answer was *worse* in the model than the current point (model 1,139 at the current point, 1,639 at the answer).
Taken in full, as before, such answers moved the poorly observed ankle and subtalar angles by 0.05-0.07 rad in
different frames every iteration with the EOM residual at its penalty level: the wandering of issue 14.  With the line
search the objective decreased monotonically (Eb015pi: 3.5e8 -> 7.6e3 in 12 iterations with the fixed trust region;
with the update below 7,843 at 8 and 7,797 at 20, still not converged, 297 s).  With the safeguarded active set
of the time (the primal-dual rule only, "Method, and why") Eb015pi converged in 10 iterations, 107 s, by the full-step
test, none of its QPs settled; with the interior point and its crossover every QP settles and Eb015pi converges in 8
iterations, solve 27 s against 100 s (force residual 0.33 %BW RMS, peak 0.41 % of the peak external force, moment
0.42 %, marker RMS 6.6 -> 8.7 mm, largest coordinate change 4.1 deg RMS: every target, each as good as before or
better), its stationarity certified; ``c3d/edge/TYPE-3.c3d`` runs 20 iterations in 43 s wall time (before 72 s, its
first six QPs unsettled), every QP settled, and
ends at cost 15,946 with a predicted decrease of 0.07 -- not yet the 0.01 of the stationarity test, which it passes at
the 22nd iteration (the QPs' exact answers take another path than the earlier incumbents, which stood at 14,905 and
still fell by 2-7 per iteration at 20).  At that stationary point TYPE-3 meets the residual targets but not the
kinematic ones: marker RMS 7.7 -> 18.6 mm, largest coordinate change 11.8 deg RMS, the mass 65.0 -> 70.7 kg (4.4
prior sds): the plates' loads and the markers do not agree there, which no QP method changes.  The trust region (``trust_region``, 0.1 rad) is the least
radius: a step it cut whose true decrease is at least 3/4 of the model's doubles it, up to ``TRUST_REGION_GROWTH``
(8) times, and a poor (below 1/4) or backtracked one halves it (Nocedal & Wright, Alg. 4.1).  ``c3d/edge/TYPE-3.c3d``
needs 0.5-1.2 rad of ankle correction at 4.52 s: with the fixed 0.1 rad region its first 12 steps were cut to 8-46 %,
the objective at 8.2e6 after 12 iterations; with the update 1.0e5 after 6.

Stopping.  A result is declared converged when, at the last iteration, (1) the contact set did not change, (2) the
point is stationary -- the QP was solved to its minimum (settled: its held set's KKT check passed, or the interior
point's duality gap is below ``IPM_GAP · STATIONARITY``; and its answer is the model's minimum towards it) and predicts a decrease of the objective of at most ``STATIONARITY`` (0.01, in units of ½χ²: the
remaining Gauss-Newton step is at most 0.14 of a posterior standard deviation in the metric of the QP's Hessian, since
the predicted decrease bounds ½·pᵀHp), or the QP's whole step, taken in full, changes no coordinate by more than
``tolerance`` (the earlier test, now only for full steps: a step shortened by the line search is not small because the
point is stationary) -- and (3) the equations of motion are met to their stated tolerance: the RMS of their residual,
in its own standard deviations (``eom_sd_bw``, or the propagated parameter prior without plates), at most
``EOM_RESIDUAL_SD_LIMIT`` (10: 1 %BW with the default 0.1 %BW sd, the residual-force limit of the issue's targets;
the running trial's stationary point keeps 3.0 sds, 0.6 %BW).  The largest coordinate step over all frames is not, alone, a convergence measure: in a
flat valley (coordinates the markers barely resolve) a large step may change the objective by nothing, and after a
shortened step a small one says nothing.  ``info["history"]`` records per iteration the objective (``cost``), the
predicted and actual decreases, the line search's trials, whether the QP settled (``qp_settled``; its held-set solves
``active_set_solves`` and ``interior_point_iterations``, 0 when the previous held set settled) and the model's best
point on the segment (``qp_segment_minimum``, 1 = the QP's answer), and the EOM residual in its sds
(``eom_residual_sd``).  The full-step test can end the iteration on a QP that did not settle (the interior point
stopped at its iteration limit or on a factorisation it could not make, and the crossover did not settle: its answer
the best feasible point of its rounds, "Method"; not seen on the shared trials): the result then obeys the equations of motion and the contact
constraints to their tolerances but its optimality is not certified -- ``info["stationarity_certified"]`` (and the
summary's ``stationarity_certified``) is False and a warning says a lower cost may exist; True when the last QP settled.

Penalty continuation.  The EOM rows are constraints relaxed to a penalty; how far a stationary point leaves them depends
on the penalty's strength against the markers' (whose sd, with plates, is the trial's own: a clean trial's markers are
stiff).  A point stationary with the residual above the limit is solved once more from the input with the penalty
``k²`` times stiffer, ``k = 2 r / EOM_RESIDUAL_SD_LIMIT`` for the residual ``r`` sds: were the residual inversely
proportional to the penalty's sd, it would end at half the limit (the standard step of a quadratic-penalty method,
Nocedal & Wright 2006, ch. 17).  It responds more weakly (synthetic walking with a 2 Hz horizontal plate bias of
5-7 %BW and stiff markers: 11-13 sds -> 8.5-9.7 with k 2.2-2.6), so up to ``CONTINUATION_STEPS`` (2) solves, each
stiffening by the same rule, while each lowers the residual by a tenth.  Its limit is the same 1 %BW (in the unscaled sds, as ``info["history"]`` reports them);
a warning and ``info["eom_penalty_continuation"]`` (the scale ``k``, the steps, the first solve's residual and iterations)
say so; the parameters' posterior sds are then those under the stiffened penalty.  Data that cannot be balanced still
fail: the last solve stationary off the equations again, or the markers made to follow the loads beyond
``max_marker_increase_m``.

No unconverged result is returned: after ``max_iterations`` QPs without convergence, at a stationary point whose
equations of motion stay off (after the continuation), when no step decreases the objective even with fresh Jacobians, or when a QP is
infeasible, :class:`gaitopt.errors.SolveError` says which (and, for a run out of iterations, at which iterations the QP
did not reach its minimum).  Inputs the data make infeasible are named: a loaded plate whose centre of pressure is far
from every foot (a plate under no foot), and measured loads that the markers cannot follow (plates and markers out of
sync: the marker RMS would grow by more than ``max_marker_increase_m``).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
import scipy.sparse as sp

from gaitopt.dynamics import inverse_dynamics
from gaitopt.errors import InputFileError, MissingDataError, ModelError, SolveError
from gaitopt.frames import STANDARD_GRAVITY, skew
from gaitopt.grf import DEFAULT_SMOOTHNESS_TIME, ContactLoads, DEFAULT_FRICTION, detect_contacts, estimate_ground_velocity, foot_loads_from_point_forces
from gaitopt.grf.contact import walking_heading
from gaitopt.grf.split import plate_wrench
from gaitopt.grf.wrench import cop_from_wrench, floating_base_body
from gaitopt.kinematics import DEFAULT_CUTOFF_HZ, IKProblem, Kinematics, acceleration_weights, marker_errors
from gaitopt.kinematics.trunk import trunk_body
from gaitopt.model.model import MarkerSpec
from gaitopt._blas import single_blas_thread
from gaitopt.reconstruct.spline import SplineDerivatives
from gaitopt.reconstruct.types import Reconstruction

__all__ = ["reconstruct", "difference_operators", "DEFAULT_MASS_PRIOR_SD", "DEFAULT_COM_PRIOR_SD_M", "DEFAULT_SEGMENT_PRIOR_SD"]

#: Prior sd of the whole-body mass scale: a clinical scale plus clothing and shoes (about ±1.5 kg of 75 kg).
DEFAULT_MASS_PRIOR_SD = 0.02
#: Prior sd of the trunk CoM offset, m: the spread of trunk CoM locations across regression tables
#: (de Leva 1996 vs Dempster/Winter differ by about 2 cm for the trunk).
DEFAULT_COM_PRIOR_SD_M = 0.02
#: Prior sd of a segment's own mass scale factor (a chosen value, not fitted): segment mass fractions differ between
#: regression tables (the thigh is 10.0 % of body mass in Dempster/Winter, 14.2 % in de Leva 1996), so the prior is
#: weak and the data decide within the default ±0.3 bound.
DEFAULT_SEGMENT_PRIOR_SD = 0.1
#: Marker noise scale, m, where it is not estimated from the trial (``marker_sd_m`` given as a number is the sd of a
#: marker of weight 1): soft-tissue artefact of skin markers (about 1 cm; Leardini et al. 2005).
DEFAULT_MARKER_SD_M = 0.01
#: Smallest marker noise scale estimated from a trial, m, for a marker of the trial's mean weight: an optical system's
#: reconstruction noise (sub-millimetre to about 1 mm); exact (synthetic) markers would otherwise freeze the kinematics.
MARKER_SD_FLOOR_M = 1e-3
#: Marker information (m²/rad² or m²/m²) below which a coordinate is unobserved: one unit-weight marker 1 cm from the axis.
UNOBSERVED_INFORMATION = 1e-4
#: The split's magnitude regularisation ε (:func:`gaitopt.grf.split_wrench`'s default), for the force prior's ratio.
_SPLIT_REGULARIZATION = 1e-4
#: Coordinate step (rad or m) above which the dynamics are linearised again.
RELINEARISE_STEP = 0.02


def difference_operators(T: int, dt: float):
    """First and second time-difference operators used for ``q̇ = D₁ q`` and ``q̈ = D₂ q``.

    Central differences at interior frames; second-order one-sided differences at the two ends
    (for ``q̈`` the end rows repeat the neighbouring interior row).

    Parameters
    ----------
    T : int
        Frames (>= 3).
    dt : float
        Sample interval, s.

    Returns
    -------
    D1, D2 : scipy.sparse.csr_matrix, shape (T, T)
        In 1/s and 1/s².
    """
    if T < 3:
        raise ValueError(f"need at least 3 frames, got {T}")
    r, c, v = [], [], []
    for t in range(1, T - 1):
        r += [t, t]
        c += [t - 1, t + 1]
        v += [-0.5 / dt, 0.5 / dt]
    r += [0, 0, 0, T - 1, T - 1, T - 1]
    c += [0, 1, 2, T - 1, T - 2, T - 3]
    v += [-1.5 / dt, 2.0 / dt, -0.5 / dt, 1.5 / dt, -2.0 / dt, 0.5 / dt]
    D1 = sp.csr_matrix((v, (r, c)), shape=(T, T))
    r, c, v = [], [], []
    for t in range(T):
        k = min(max(t, 1), T - 2)
        r += [t, t, t]
        c += [k - 1, k, k + 1]
        v += [1 / dt**2, -2 / dt**2, 1 / dt**2]
    D2 = sp.csr_matrix((v, (r, c)), shape=(T, T))
    return D1, D2


class _Dynamics:
    """Floating-base wrench ``W_req`` (about the world origin) and its per-frame Jacobians."""

    def __init__(self, nominal, trunk: str, segments=()):
        self.nominal = nominal
        self.trunk = trunk
        self.segments = tuple(segments)  # bodies with their own mass scale factor theta[4 + k]
        self.m0 = {b: nominal.body_inertia(b) for b in nominal.body_names}
        self.trunk_com0 = self.m0[trunk][1].copy()

    def scales(self, theta):
        """Mass scale of every body: ``(1 + θ₀)·(1 + θ_{4+k})`` for segment ``k``, ``1 + θ₀`` for the others."""
        s = {b: 1.0 + theta[0] for b in self.m0}
        for k, b in enumerate(self.segments):
            s[b] *= 1.0 + theta[4 + k]
        return s

    def model(self, theta):
        dc = theta[1:4]
        sc = self.scales(theta)
        ch = {}
        for b, (m, c, I) in self.m0.items():
            ch[b] = (sc[b] * m, c + (dc if b == self.trunk else 0.0), sc[b] * I)
        return self.nominal.with_body_inertias(ch)

    @staticmethod
    def floating_map(model, q):
        """Per frame, ``Jᵀ`` (T, 6, 6) with ``τ_float = Jᵀ W``: the pelvis' spatial-velocity Jacobian at the
        world origin with respect to the floating coordinates (every body moves rigidly with them)."""
        pelvis_map = _Dynamics._pelvis_map_at(model)
        out = np.empty((len(q), 6, 6))
        for t in range(len(q)):
            out[t] = pelvis_map(model.set_coordinates(q[t]), model.drake_map_jacobian(q[t]))
        return out

    @staticmethod
    def _pelvis_map_at(model):
        """``pelvis_map(ctx, S)``: one frame's :meth:`floating_map` (``Jᵀ``, 6 × 6) at the positions set in ``ctx``, ``S``
        the frame's coordinate map."""
        from pydrake.multibody.tree import JacobianWrtVariable

        fi = np.array([model.coordinate_index(c) for c in model.floating_coordinates])
        plant = model.plant
        body = plant.GetBodyByName(floating_base_body(model))
        frame, Wf = body.body_frame(), plant.world_frame()

        def pelvis_map(ctx, S):
            X = body.EvalPoseInWorld(ctx)
            p_BoO_B = X.rotation().matrix().T @ (-X.translation())
            Jd = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, p_BoO_B, Wf, Wf)
            return ((Jd @ S)[:, fi]).T

        return pelvis_map

    @staticmethod
    def wrench(model, times, q, qd, qdd, JT=None):
        """``W_req`` (T, 6) about the world origin, ``[moment N·m, force N]``, world."""
        if JT is None:
            JT = _Dynamics.floating_map(model, q)
        fi = np.array([model.coordinate_index(c) for c in model.floating_coordinates])
        tau = model.inverse_dynamics(q, qd, qdd)[:, fi]
        return np.linalg.solve(JT, tau[:, :, None])[:, :, 0]

    def jacobians(self, model, times, q, qd, qdd, W0=None):
        """``[∂W/∂q, ∂W/∂q̇, ∂W/∂q̈]`` (:meth:`jacobians_and_base`' first part; ``W0`` is accepted for the old signature and not used)."""
        return self.jacobians_and_base(model, times, q, qd, qdd)[0]

    def jacobians_and_base(self, model, times, q, qd, qdd):
        """``∂W/∂q``, ``∂W/∂q̇``, ``∂W/∂q̈``, each (T, 6, nq): forward differences in ``q`` (step 1e-6) and ``q̇``
        (1e-4), exact in ``q̈`` (``W`` is linear in it: ``∂τ/∂q̈ = SᵀM S`` with Drake's mass matrix ``M`` and the
        coordinate map ``S``).

        One frame at a time, with Drake's inverse dynamics called directly on one context: the frame's positions
        are set once for all velocity perturbations (Drake keeps its position kinematics cached), the coordinate
        map is re-evaluated only for coordinates that drive coupled joints and the pelvis map only for the floating
        coordinates.  (Through :meth:`gaitopt.model.Model.inverse_dynamics` for each perturbed coordinate this was
        ~80 % of the running trial's solve time.)  The differences are taken against the base wrench of the same
        evaluation, which is returned with the pelvis maps there: ``([A, B, C], W (T, 6), JT (T, 6, 6))``, ``W`` and
        ``JT`` the values :meth:`wrench` and :meth:`floating_map` give at ``q`` (the same calls)."""
        from pydrake.multibody.tree import MultibodyForces

        T, nq = q.shape
        plant = model.plant
        ctx = model.set_coordinates(q[0]).Clone()  # this model's masses; perturbed here, not in the model
        forces = MultibodyForces(plant)
        fi = np.array([model.coordinate_index(c) for c in model.floating_coordinates])
        floating = set(fi.tolist())
        drivers = {i for _, i, _ in model.dependent_maps if i is not None}
        hq, hv = 1e-6, 1e-4
        eye = np.eye(nq)
        # every perturbed state, batched: (nq, T, nq) -> drake states (nq, T, nq_drake)
        q_p = q[None] + hq * eye[:, None, :]
        v_p = qd[None] + hv * eye[:, None, :]
        rep = lambda a: np.broadcast_to(a, (nq,) + a.shape).reshape(-1, nq)
        nd = model.nq_drake
        qd0, vd0, ad0 = model.drake_state(q, qd, qdd)
        qdq, vdq, adq = (a.reshape(nq, T, nd) for a in model.drake_state(q_p.reshape(-1, nq), rep(qd), rep(qdd)))
        _, vdv, adv = (a.reshape(nq, T, nd) for a in model.drake_state(rep(q), v_p.reshape(-1, nq), rep(qdd)))
        # The pelvis maps (floating_map's, frame by frame) at the base and the floating coordinates' perturbed positions
        # are taken in the loop below, from the positions the inverse dynamics has just set (their kinematics cached).
        pelvis_map = self._pelvis_map_at(model)
        JT0 = np.empty((T, 6, 6))
        JTq = {i: np.empty((T, 6, 6)) for i in sorted(floating)}
        # No dependent Drake positions and S the identity (the shipped humanoid): Sᵀτ is τ itself, taken without the
        # product (which adds only zeros: the same numbers).
        S_const = model.drake_map_jacobian(q[0])
        identity = not model.dependent_maps and S_const.shape == (nq, nq) and np.array_equal(S_const, np.eye(nq))

        def floating_rows(S_t, tau):
            return tau[fi] if identity else (S_t.T @ tau)[fi]

        # Gravity alone (Drake's one force element of every plant) does not depend on the velocities: for the velocity
        # perturbations the frame's force elements are evaluated once (about a tenth of the Jacobians' time).
        position_only = plant.num_force_elements() == 1

        def tau_d(v, a, keep_forces=False):
            plant.SetVelocities(ctx, v)
            if not keep_forces:
                forces.SetZero()
                plant.CalcForceElementsContribution(ctx, forces)
            return plant.CalcInverseDynamics(ctx, a, forces)

        tau0 = np.empty((T, 6))
        tq = np.empty((T, nq, 6))
        tv = np.empty((T, nq, 6))
        C = np.empty((T, 6, nq))
        for t in range(T):
            S = model.drake_map_jacobian(q[t])
            plant.SetPositions(ctx, qd0[t])
            tau0[t] = floating_rows(S, tau_d(vd0[t], ad0[t]))
            JT0[t] = pelvis_map(ctx, S)
            M = plant.CalcMassMatrix(ctx)
            C[t] = ((S.T @ M @ S)[fi])
            for i in range(nq):
                tv[t, i] = floating_rows(S, tau_d(vdv[i, t], adv[i, t], keep_forces=position_only))
            for i in range(nq):
                Si = model.drake_map_jacobian(q_p[i, t]) if i in drivers else S
                plant.SetPositions(ctx, qdq[i, t])
                tq[t, i] = floating_rows(Si, tau_d(vdq[i, t], adq[i, t]))
                if i in floating:
                    JTq[i][t] = pelvis_map(ctx, Si)
        W = np.linalg.solve(JT0, tau0[:, :, None])[:, :, 0]  # (T, 6)
        JTq_all = np.broadcast_to(JT0[:, None], (T, nq, 6, 6)).copy()
        for i, J in JTq.items():
            JTq_all[:, i] = J
        Wq = np.linalg.solve(JTq_all, tq[..., None])[..., 0]  # (T, nq, 6)
        Wv = np.linalg.solve(np.broadcast_to(JT0[:, None], (T, nq, 6, 6)), tv[..., None])[..., 0]
        A = np.transpose(Wq - W[:, None], (0, 2, 1)) / hq
        B = np.transpose(Wv - W[:, None], (0, 2, 1)) / hv
        Cw = np.linalg.solve(JT0, C)
        return [A, B, Cw], W, JT0

    def parameter_jacobian(self, model, theta, q, W, qd, qdd, JT=None):
        """``∂W/∂θ`` (T, 6, 4 + K) at the accelerations ``qd``, ``qdd``: mass scale (exact, W is linear in it), trunk
        CoM offset (exact, from the trunk's motion) and the K segment scale factors (exact: the segment's own share
        of W, divided by its factor)."""
        T = len(q)
        out = np.zeros((T, 6, 4 + len(self.segments)))
        out[:, :, 0] = W / (1.0 + theta[0])
        if self.segments:
            JT = self.floating_map(model, q) if JT is None else JT
            for k, b in enumerate(self.segments):
                m, c, I = model.body_inertia(b)
                # W is linear in each body's mass and inertia: doubling them adds exactly the body's own share.
                W_twice = self.wrench(model.with_body_inertias({b: (2.0 * m, c, 2.0 * I)}), None, q, qd, qdd, JT=JT)
                out[:, :, 4 + k] = (W_twice - W) / (1.0 + theta[4 + k])
        # Trunk CoM offset, exact: moving the trunk's CoM by R_WB·e_j (its central inertia held) changes its required
        # force m(a_C − g) by m(α×e + ω×(ω×e)) and the moment about the origin by e×F + p_WC×dF (a point mass moving
        # rigidly with the trunk; the rotational terms do not change).
        out[:, :, 1:4] = self._trunk_com_columns(model, q, qd, qdd)
        return out

    def _trunk_com_columns(self, model, q, qd, qdd):
        """``∂W/∂δc`` (T, 6, 3) of the trunk CoM offset in the trunk frame, at the model's current trunk CoM."""
        plant = model.plant
        ctx = model.set_coordinates(q[0]).Clone()
        body = plant.GetBodyByName(self.trunk)
        m, c, _ = model.body_inertia(self.trunk)
        g = np.asarray(model.gravity_W, float)
        q_d, v_d, a_d = model.drake_state(q, qd, qdd)
        out = np.empty((len(q), 6, 3))
        for t in range(len(q)):
            plant.SetPositions(ctx, q_d[t])
            plant.SetVelocities(ctx, v_d[t])
            X = body.EvalPoseInWorld(ctx)
            V = body.EvalSpatialVelocityInWorld(ctx)
            A = plant.CalcSpatialAccelerationsFromVdot(ctx, a_d[t])[int(body.index())]
            R = X.rotation().matrix()
            w, al, a_o = V.rotational(), A.rotational(), A.translational()
            r = R @ c
            p_c = X.translation() + r
            F = m * (a_o + np.cross(al, r) + np.cross(w, np.cross(w, r)) - g)
            E = R  # columns: the trunk axes in world
            dF = m * (np.cross(al, E.T) + np.cross(w, np.cross(w, E.T)))  # (3 axes, 3)
            dM = np.cross(E.T, F) + np.cross(p_c, dF)
            out[t, :3], out[t, 3:] = dM.T, dF.T
        return out


def _trial_rows(trial_times, times):
    idx = np.clip(np.searchsorted(trial_times, times), 1, len(trial_times) - 1)
    idx = np.where(np.abs(trial_times[idx - 1] - times) <= np.abs(trial_times[idx] - times), idx - 1, idx)
    dt = float(np.median(np.diff(trial_times))) if len(trial_times) > 1 else 1.0
    if np.max(np.abs(trial_times[idx] - times)) > 0.01 * dt:
        raise InputFileError("the kinematics' times are not frames of the trial; reconstruct the trial the kinematics were solved on")
    return idx


def reconstruct(
    model,
    trial,
    kinematics,
    *,
    measured=None,
    marker_weights=None,
    cutoff_hz: float | None = None,
    mu: float | None = None,
    estimate_parameters: bool | None = None,
    mass_prior_sd: float = DEFAULT_MASS_PRIOR_SD,
    mass_bound: float = 0.15,
    com_prior_sd: float = DEFAULT_COM_PRIOR_SD_M,
    com_bound_m: float = 0.05,
    com_axes: str = "horizontal",
    segment_masses=None,
    segment_prior_sd: float = DEFAULT_SEGMENT_PRIOR_SD,
    segment_bound: float = 0.3,
    marker_sd_m: float | None = None,
    floor_tolerance_m: float = 0.005,
    slide_speed_mps: float = 0.05,
    max_marker_increase_m: float = 0.02,
    plate_foot_distance_m: float = 0.15,
    trust_region: float = 0.1,
    max_iterations: int | None = None,
    tolerance: float = 1e-3,
    eom_sd_bw: float = 1e-3,
    soften_contact_penalties: bool = True,
    kinematic_prior: str = "input",
    rate_ends: bool = True,
    forces_at_floor: bool = True,
    jerk_rolloff: bool | None = None,
    no_plate_loads: str = "split",
    estimated=None,
    progress: Callable[[int, int], None] | None = None,
):
    """Solve coordinates, sole contact forces and body parameters together (see the module docstring).

    Parameters
    ----------
    model : gaitopt.model.model.Model
        With six floating coordinates and sole contact points for each foot.
    trial : gaitopt.io.trial.Trial
        The markers (T_trial, M, 3) m, world; plates used only through ``measured``.
    kinematics : gaitopt.kinematics.types.Kinematics
        Initial guess on frames of ``trial`` (e.g. ``gaitopt.pipeline.run(...).kinematics``),
        uniformly sampled, at least 5 frames.
    measured : gaitopt.grf.types.ContactLoads, optional
        The trial's plates assigned to the feet (:func:`gaitopt.grf.assign_plates_to_feet`) on the
        kinematics' frames: where a foot's measured vertical force exceeds 20 N it is that foot's
        known load.  Default None: every foot in contact gets free point forces.
    marker_weights : mapping, optional
        IK marker weights (as for :func:`gaitopt.kinematics.solve_trajectory`).
    cutoff_hz : float, optional
        Cut-off of the acceleration penalty (Hz); default the kinematics' own
        (``kinematics.info["cutoff_hz"]``), else 6 Hz.
    mu : float, optional
        Friction coefficient of the pyramid (default :data:`gaitopt.grf.DEFAULT_FRICTION`).
    estimate_parameters : bool, optional
        Solve the mass scale and trunk CoM offset (and the ``segment_masses`` factors); False keeps the model's.
        Default (None): estimated with ``measured`` loads, kept without.  Without measured loads every contact force
        is free, so the forces absorb any change of the masses or of the trunk CoM and the dynamics cannot tell the
        parameters; only the force regularisation would then decide them, and it pulls the mass down (smaller
        forces cost less): on the running trial without plates (IK at 6 Hz) the mass went to its lower bound
        (72.8 -> 61.9 kg) and the median per-foot vertical GRF error against the plates to 30.6 %BW (19.7 %BW with
        the parameters kept; the split 18.6 %BW).
    mass_prior_sd, mass_bound : float
        Prior sd and bound of the mass scale's deviation from 1 (fractions).
    com_prior_sd, com_bound_m : float
        Prior sd and bound of each trunk CoM offset component, m.
    com_axes : {"horizontal", "all"}
        Which components of the trunk CoM offset are estimated.  ``"horizontal"`` (default), as OpenSim RRA's
        ``adjust_com_to_reduce_residuals`` (which moves the torso CoM to cancel the mean MX and MZ residuals): the two
        trunk-frame axes other than its long axis (the body axis closest to the world vertical over the trial),
        which carry the mean horizontal residual moment; the long-axis component only acts through horizontal
        accelerations and trunk lean, is poorly determined, and went to its bound on subject01_walk1 (-5 cm) when
        estimated.  ``"all"``: the three.
    segment_masses : sequence of str or "all", optional
        Bodies that get their own mass scale factor ``1 + σ_k`` (mass and central inertia) on top of
        the whole-body scale (default None: none); ``"all"`` is every body with mass.  Reported per
        segment in ``parameters["segment_mass_scale"]``.
    segment_prior_sd, segment_bound : float
        Prior sd (default :data:`DEFAULT_SEGMENT_PRIOR_SD`) and bound of each ``σ_k`` (fractions).
    marker_sd_m : float, optional
        Marker error scale of the cost, m: the sd of a marker of weight 1 (weights the data against the priors and the
        equations of motion).  Default, with ``measured`` loads: estimated from the input kinematics (see
        ``_marker_noise_sd``), the scatter of the weighted marker errors about each marker's mean offset, at least
        :data:`MARKER_SD_FLOOR_M` for a marker of the mean weight; without, :data:`DEFAULT_MARKER_SD_M`.
    floor_tolerance_m : float
        How far a point in contact may be from its rest height, m (shoe sole and heel-pad
        compression under load are 5–10 mm).
    slide_speed_mps : float
        Largest horizontal speed of a point in contact relative to the floor, m/s.
    soften_contact_penalties : bool
        Default True: a point the detection puts in contact while the input kinematics have it above its rest height
        or moving (the detection's hysteresis admits points up to ``height_off`` above rest and ``speed_off``: a
        rolling heel, a landing toe; 49 mm and 2.9 m/s on the running trial) has the sd of its floor penalty raised
        to its input height offset and of its no-slip penalty to its input displacement per frame, so the penalties
        keep a point at rest at rest and do not drag a moving one onto the floor (see the module docstring).  False:
        ``floor_tolerance_m`` and ``slide_speed_mps·Δt`` for every point in contact.
    max_marker_increase_m : float
        Largest increase of the mean marker RMS over the input kinematics before the data are
        declared inconsistent (plates and markers out of sync), m.
    plate_foot_distance_m : float
        Largest horizontal distance from a loaded plate's CoP to the nearest sole point, m.
    trust_region : float
        Largest change of any coordinate per iteration (rad or m) to start with, and the least: a step cut by it whose
        true decrease of the objective is at least 3/4 of the QP's prediction doubles it, up to
        :data:`TRUST_REGION_GROWTH` times this value; a poor or shortened step halves it again (module docstring).
    max_iterations : int, optional
        QPs before the solve is declared unconverged: default 20, and 60 with ``no_plate_loads="split"`` without
        measured loads (every load known: one banded factorisation per QP, no friction active set, and the step is
        backtracked on the nonlinear cost, so more iterations are cheap and safe; the Gauss-Newton iteration converges
        only linearly there, its residual being far from zero in units of its sd: Vicon_analysis took 44).
    kinematic_prior : {"input", "markers"}
        ``"input"`` (default): the kinematic part of the cost is trajectory IK's posterior about the input (the
        markers' gradient at the input is subtracted, module docstring); ``"markers"``: markers and the correction's
        smoothness only (the input is pulled towards a less smoothed marker fit).
    rate_ends : bool
        Default True: a point's first and last frame in contact pay the force-rate penalty for the step from (to) the
        zero force it has off contact, as in the split (:func:`gaitopt.grf.split_wrench`, whose rate term runs over
        every point and frame); False: only consecutive frames in contact are coupled, so a point could take its
        whole load at its first frame (subject01_walk1, no plates: landing frames 110-180 N above the plates).
    forces_at_floor : bool
        Default True: a sole point's force acts at the floor under it (``z = z_floor``), as in the split
        (:func:`gaitopt.grf.split_wrench`): the ground pushes at the floor, and a model sole point resting 4-5 cm above it
        (subject01's feet) is marker placement, not a lever for its shear.  False: at the sole point itself.
    jerk_rolloff : bool, optional
        Add to the correction's acceleration penalty (trajectory IK's, weights ``λ`` for the cut-off ``f_c``) a jerk
        term ``λ/(ω_c Δt)²·|Δ³(q − q_in)|²``, ``ω_c = 2π f_c``: the correction's prior then rolls off above the same
        cut-off instead of leaving every frequency above it equally cheap per newton of force (a correction ``δq`` at
        ``ω`` changes the force as ``ω² δq`` and costs ``λ ω⁴ δq²``), which let the solve buy the force prior's share and
        smoothness with sub-degree corrections there.  Default (None): without known loads only (with plates, or the split's
        loads with ``no_plate_loads="split"``, the known loads decide the forces, and the with-plates results are kept).  Measured without plates
        (``studies/consistency_study.py --c3d --no-plates``, median per-foot vertical %BW / worst window, before ->
        after): running 11.0/12.8 -> 9.6/11.4, subject01_walk1 3.9/19.9 -> 4.1/19.7, PiG_Motion3_FF 11.8/13.3 ->
        10.6/12.1, gait-pig 15.6/18.6 -> 15.6/18.7, Vicon_analysis 13.3/13.3 -> 12.6/12.9; the 1.2 s synthetic walk
        against its truth, per-foot vertical 5.07/5.54 -> 4.27/4.58 %BW RMS, total 1.34 -> 0.87.
    no_plate_loads : {"split", "free"}
        Without ``measured`` loads: ``"split"`` (default), the split's per-foot loads (``estimated``, the pipeline's ``grf_estimated``) are the known load of
        every foot at every frame, in the role the plates have with plates (force, CoP and free moment; a foot the split
        leaves unloaded has zero load, not free forces), and the solve makes the coordinates obey the floating-base
        equations with them; the body parameters stay at the model's (the split's total force comes from the same model's
        mass: estimating the mass from it would be circular); ``"free"``, every foot in contact gets free point forces
        (further from force plates than the split on five of the six trials measured: module docstring, round five).
        Ignored with ``measured`` loads.
    estimated : gaitopt.grf.types.ContactLoads, optional
        The split's loads for ``no_plate_loads="split"``, on the kinematics' frames; default
        :func:`gaitopt.grf.estimate_grf` ``(model, kinematics, trunk="as-is")`` (as the pipeline computes them).
    eom_sd_bw : float
        Standard deviation, in body weights (and body weight × 1 m for moments), of the residual the
        equations of motion may keep (default 0.1 % BW, below force-plate accuracy): the floating-base
        rows are enforced as a stiff penalty, so that data no motion can balance exactly (an end
        frame, a plate artefact) leave a small reported residual instead of an infeasible QP.  Without ``measured``
        loads (parameters not estimated) the residual's covariance adds the segment-mass and trunk-CoM priors
        propagated to the wrench (see the module docstring).
    tolerance : float
        Largest coordinate change (rad or m) of the QP's whole step, taken in full, at which the point counts as
        stationary (the other test: the QP's predicted decrease of the objective at most :data:`STATIONARITY`; module
        docstring, "Convergence and failure").

    progress : callable, optional
        ``progress(iterations_done, max_iterations)`` after each SQP iteration (e.g. a progress bar: a QP of a long
        hybrid trial takes seconds to tens of seconds).
    Returns
    -------
    gaitopt.reconstruct.types.Reconstruction

    Raises
    ------
    gaitopt.errors.SolveError
        An infeasible QP, a failed convergence, a plate under no foot, or plates and markers out of sync.
    gaitopt.errors.InputFileError
        Kinematics not on the trial's frames.
    """
    t_start = time.perf_counter()
    mu = DEFAULT_FRICTION if mu is None else float(mu)
    if no_plate_loads not in ("free", "split"):
        raise ValueError(f"no_plate_loads must be 'free' or 'split', got {no_plate_loads!r}")
    for name, loads in (("measured", measured), ("estimated", estimated)):
        if loads is not None and not isinstance(loads, ContactLoads):
            raise TypeError(f"reconstruct({name}=...): per-foot ContactLoads (gaitopt.grf.assign_plates_to_feet for plates), "
                            f"got {type(loads).__name__}")
    split = measured is None and no_plate_loads == "split"
    if split and estimated is None:
        from gaitopt.grf import estimate_grf

        estimated = estimate_grf(model, kinematics, trunk="as-is")
    known = measured if measured is not None else (estimated if split else None)  # the loads the solve takes as given
    if max_iterations is None:
        max_iterations = 60 if split else 20
    refuse_segments = estimate_parameters is None and measured is None  # segment masses asked for but not estimable
    if estimate_parameters is None:
        estimate_parameters = measured is not None
    S = _Settings(mu=mu, estimate_parameters=estimate_parameters, mass_prior_sd=mass_prior_sd, mass_bound=mass_bound,
                  com_prior_sd=com_prior_sd, com_bound_m=com_bound_m, segment_prior_sd=segment_prior_sd, segment_bound=segment_bound,
                  marker_sd_m=marker_sd_m, floor_tolerance_m=floor_tolerance_m, slide_speed_mps=slide_speed_mps,
                  max_marker_increase_m=max_marker_increase_m, trust_region=trust_region, max_iterations=max_iterations,
                  tolerance=tolerance, eom_sd_bw=eom_sd_bw, soften=soften_contact_penalties, center=kinematic_prior == "input", rate_ends=rate_ends,
                  floor_z=None if not forces_at_floor else 0.0, known_loads="measured" if measured is not None else no_plate_loads,
                  fresh_jacobians=split, facet_heading=walking_heading(model, np.asarray(kinematics.q, float)))
    pb = _setup(model, trial, kinematics, marker_weights)
    if marker_sd_m is None:
        # with plates the markers trade against measured loads: their noise as the trial shows it; without, the
        # fixed scale the no-plate sweeps chose (module docstring: no other value was better on every trial).  The floor
        # holds for a marker of the mean weight, so that a common factor of the weights changes nothing.
        floor = MARKER_SD_FLOOR_M * float(np.sqrt(np.mean(pb.w[pb.w > 0]))) if np.any(pb.w > 0) else MARKER_SD_FLOOR_M
        S = dataclasses.replace(S, marker_sd_m=DEFAULT_MARKER_SD_M if measured is None else
                                max(_marker_noise_sd(pb.prob, np.asarray(kinematics.q, float), pb.targets, pb.w), floor))
    pl = _known_plate_loads(model, kinematics, known, pb, plate_foot_distance_m, every_frame=split, plates=trial.forceplates)
    par = _body_parameters(model, kinematics, segment_masses, estimate_parameters, com_axes)
    if refuse_segments:
        check_segment_masses(model, segment_masses, measured=False)
    q = np.array(kinematics.q, float)
    if jerk_rolloff is None:
        jerk_rolloff = known is None
    acc = _acceleration_weights(pb, q, cutoff_hz or kinematics.info.get("cutoff_hz") or DEFAULT_CUTOFF_HZ, jerk=bool(jerk_rolloff))
    con = _contact_setup(model, trial, known, pb, pl, q, plate_foot_distance_m)
    # the feet's floor (their lowest sole point, median over the frames): the same with plates and without
    X = _moment_point_change(model, q[pb.interior], float(np.median(np.min(con.pc_in[..., 2], axis=1))))
    if known is None and not estimate_parameters:
        S = dataclasses.replace(S, eom_weight=_unestimated_parameter_weight(model, pb, par, q, S, X))
    else:
        S = dataclasses.replace(S, eom_weight=sp.block_diag(list(np.einsum("tki,tkj->tij", X, X) / S.eom_sd_bw**2), format="csr"))
    if S.floor_z is not None:
        S = dataclasses.replace(S, floor_z=con.floor)
    marker_rms0 = _mean_marker_rms(pb, q)
    with single_blas_thread():  # small dense blocks: BLAS threads only spin (gaitopt._blas)
        sol = _iterate(model, pb, pl, par, acc, con, S, q, known, progress)
        first = sol.history[-1]
        k, r, steps = 1.0, first["eom_residual_sd"], 0
        # Stationary with the equations of motion off: the penalty was too weak for these markers, or the data cannot be
        # balanced.  Penalty continuation (module docstring, "Convergence and failure"): from the input again, the penalty
        # stiffened so that, were the residual inversely proportional to it, it would end at half the limit; at most
        # CONTINUATION_STEPS times, and only while each solve brings the residual down by a tenth.
        while (not sol.converged and len(sol.history) < max_iterations and r > EOM_RESIDUAL_SD_LIMIT and steps < CONTINUATION_STEPS
               and (steps == 0 or r < 0.9 * r_prev)):
            r_prev, steps = r, steps + 1
            k *= 2.0 * r / EOM_RESIDUAL_SD_LIMIT
            S = dataclasses.replace(S, eom_weight=S.eom_weight * (k**2 / S.eom_penalty_scale), eom_penalty_scale=k**2)
            sol = _iterate(model, pb, pl, par, acc, con, S, q, known, progress)
            for h in sol.history:  # in the unscaled sds, as the first solve's and the limit
                h["eom_residual_sd"] = h["eom_residual_sd"] / k
            r = sol.history[-1]["eom_residual_sd"]
            sol = sol._replace(continuation={"penalty_scale": float(k), "steps": steps, "first_solve_eom_residual_sd": float(first["eom_residual_sd"]),
                                             "first_solve_iterations": int(first["iteration"])})
        if sol.converged and sol.continuation:
            warnings.warn(f"{pb.src}: the consistent reconstruction ended with the equations of motion {first['eom_residual_sd']:.2g} "
                          f"standard deviations off (more than {EOM_RESIDUAL_SD_LIMIT:g}); solved again with their penalty {k:.2g}x "
                          f"stiffer, it converged {r:.2g} sds off (summary: consistent.eom_penalty_continuation)", stacklevel=2)
    if not sol.converged:
        last = sol.history[-1]
        warnings.warn("consistent reconstruction history: " + "; ".join(f"{h['iteration']}: step {h['step']:.3g} ({h['step_coordinate']} at "
                      f"{h['step_time_s']:.3f} s), EOM {h['eom_force_rms_bw']:.2e} BW, cost {h['cost']:.6g}, predicted decrease "
                      f"{h['predicted_decrease']:.3g}" for h in sol.history), stacklevel=2)
        n_it = len(sol.history)
        state = (f"last step {last['step']:.2e}, equations of motion off by {last['eom_force_rms_bw']:.2e} BW "
                 f"({last['eom_residual_sd']:.2g} of their sd RMS), cost {last['cost']:.6g}, predicted decrease {last['predicted_decrease']:.3g}")
        if n_it < max_iterations and last["eom_residual_sd"] > EOM_RESIDUAL_SD_LIMIT:
            again = (f", also when solved again with their penalty {sol.continuation['penalty_scale']:.2g}x stiffer (first "
                     f"{sol.continuation['first_solve_eom_residual_sd']:.2g} sds off)") if sol.continuation else ""
            why = (f"the iteration is stationary with the equations of motion {last['eom_residual_sd']:.2g} standard deviations off "
                   f"(more than {EOM_RESIDUAL_SD_LIMIT:g}){again}: ")
        elif n_it < max_iterations:
            why = "the QP's step does not decrease the cost even with fresh Jacobians (no descent direction): "
        else:
            unsettled = [h["iteration"] for h in sol.history if not h["qp_settled"] or h["qp_segment_minimum"] < 1.0]
            why = (f"the cost was still decreasing; the QP's friction-facet active set did not reach its minimum at iterations "
                   f"{unsettled} (then the step is the model's best point towards the QP's answer, short of a full SQP step): "
                   if unsettled else "the cost was still decreasing: ")
        raise SolveError(f"{pb.src}: the consistent reconstruction did not converge in {n_it} iterations ({state}); {why}"
                         f"{_iterate_state(model, kinematics, pb, par, S, sol, marker_rms0)}; the result is not usable: "
                         + _infeasibility_hint(known, S.known_loads))
    return _results(model, kinematics, known, pb, pl, par, acc, con, S, sol, marker_rms0, t_start)


#: Largest RMS change of a joint angle (deg) and of a translation (m) from the input kinematics that a dynamically
#: consistent result is expected to need: the upper end of "less than 2-5 deg (or less than 2 cm for translations)" in
#: OpenSim's simulation best practices (Hicks et al. 2015, J Biomech Eng 137: 020905) for RRA's kinematic changes.
KINEMATIC_CHANGE_LIMITS = (5.0, 0.02)


def _warn_far_from_kinematics(src, info: dict, params: dict, S) -> None:
    """Warn when a converged result departs from the input kinematics beyond :data:`KINEMATIC_CHANGE_LIMITS`, or its mass
    from the given one by more than 3 prior sds: it obeys the equations of motion, but the loads and the markers may
    disagree (plates off their markers, a wrong mass), and the kinematics are no longer the markers'."""
    deg, metres = KINEMATIC_CHANGE_LIMITS
    change, units = info["coordinate_rms_change"], info["coordinate_rms_change_units"]
    far = [f"{n} {v:.1f} deg" for n, v in change.items() if units[n] == "deg" and v > deg]
    far += [f"{n} {1000 * v:.0f} mm" for n, v in change.items() if units[n] == "m" and v > metres]
    if far:
        warnings.warn(f"{src}: the consistent reconstruction moved far from the input kinematics (RMS change beyond {deg:g} deg / "
                      f"{1000 * metres:g} mm, Hicks et al. 2015): {', '.join(far)}; it obeys the equations of motion, but the loads "
                      "and the markers may disagree (plates and markers out of sync, a wrong mass): compare "
                      "marker_errors_consistent.sto with IK's", stacklevel=3)
    odd = []
    if params.get("estimated") and abs(params["mass_scale"] - 1.0) > 3 * S.mass_prior_sd:
        m = params["total_mass_kg"]
        odd.append(f"the mass scale {params['mass_scale']:.3f} ({(params['mass_scale'] - 1.0) / S.mass_prior_sd:+.1f} prior sd; "
                   f"total mass {m['before']:.1f} -> {m['after']:.1f} kg)")
    if params.get("at_bound"):
        odd.append("at their bounds, where the bound and not the data decides them: " + ", ".join(params["at_bound"]))
    if odd:
        warnings.warn(f"{src}: the consistent reconstruction's body parameters went far from their priors: {'; '.join(odd)}; the loads "
                      "and the markers may disagree (a wrong mass, plates and markers out of sync), or the model's segment masses do "
                      "not fit this subject: check them before using model_consistent", stacklevel=3)


def _marker_noise_sd(prob, q, targets, w) -> float:
    """The markers' noise scale in a fit: the sd, per axis, of a marker of weight 1 about its mean offset, m.

    ``σ² = Σ_tm w_tm |e_tm − ē_m|² / (3 n)`` over the ``n`` observed marker-frames, with ``e_tm = p_m(q_t) − y_tm`` and
    ``ē_m`` marker ``m``'s weighted mean error over the frames.  A marker of weight ``w`` then has sd ``σ/√w``, as the
    weighted least squares of IK assume, so that scaling every weight by ``k`` scales ``σ²`` by ``k`` and the cost's
    ``w/σ²`` not at all (IK's weights are relative: OpenSim's and gaitopt's IK give the same answer for any common
    factor).  The mean offset is left out: an offset that holds over the whole trial is the model's marker placed
    elsewhere on its segment than the subject's, not noise, and the marker term's curvature -- all the consistent solve
    keeps of it about the input (``kinematic_prior="input"``) -- is what trades the markers against the dynamics.  The
    fit's own residuals underestimate the noise a little (the coordinates took up part of it).

    Parameters
    ----------
    prob : gaitopt.kinematics.IKProblem
        The markers' problem (its forward kinematics).
    q : ndarray, shape (T, nq)
        The fitted coordinates.
    targets : ndarray, shape (T, M, 3)
        Marker positions, m.
    w : ndarray, shape (T, M)
        Weights, zero where a marker is missing.

    Returns
    -------
    float
        ``σ``, m (0 with no marker observed).
    """
    e = prob.fk(q, jacobian=False) - targets
    w = np.where(np.isfinite(e).all(axis=2), w, 0.0)
    e = np.where(w[..., None] > 0, e, 0.0)
    n = int((w > 0).sum())
    if n == 0:
        return 0.0
    sw = w.sum(axis=0)
    mean = np.einsum("tm,tmk->mk", w, e) / np.where(sw > 0, sw, 1.0)[:, None]
    d = np.where(w[..., None] > 0, e - mean[None], 0.0)
    return float(np.sqrt(np.einsum("tm,tmk->", w, d**2) / (3 * n)))


def _mean_marker_rms(pb, q) -> float:
    """The mean over frames of the markers' RMS error at coordinates ``q``, m."""
    return float(np.nanmean(marker_errors(pb.prob, q, pb.targets, pb.w)[1]))


def _coordinate_rms_change(model, kinematics, q):
    """Each coordinate's RMS change from the input kinematics (rad or m), and which coordinates are rotations."""
    d_rms = np.sqrt(np.mean((q - np.asarray(kinematics.q, float)) ** 2, axis=0))
    return d_rms, np.array([u == "rad" for u in model.coordinate_units])


def _iterate_state(model, kinematics, pb, par, S, sol, marker_rms0) -> str:
    """Where an unconverged solve stands against the input kinematics: how far it had to leave them (marker RMS, the
    largest coordinate change) and the mass, for the error message (a solve that must move far from the markers or the
    given mass to balance the loads points at loads and markers that disagree)."""
    rms1 = _mean_marker_rms(pb, sol.q)
    d_rms, rot = _coordinate_rms_change(model, kinematics, sol.q)
    text = f"at the last iterate the marker RMS is {1000 * rms1:.1f} mm (the input kinematics' {1000 * marker_rms0:.1f})"
    if rot.any():
        k = int(np.flatnonzero(rot)[np.argmax(d_rms[rot])])
        text += f", the largest coordinate change {np.rad2deg(d_rms[k]):.1f} deg RMS ({model.coordinate_names[k]})"
    if S.estimate_parameters and len(sol.theta):
        m1 = float(par.dyn.model(sol.theta).total_mass)
        text += (f", the mass {m1:.1f} kg ({float(model.total_mass):.1f} given, {float(sol.theta[0]) / S.mass_prior_sd:+.1f} prior sd)")
    return text


@dataclass(frozen=True)
class _Settings:
    """The scalar options of :func:`reconstruct` the steps share (units as documented there)."""

    mu: float
    estimate_parameters: bool
    mass_prior_sd: float
    mass_bound: float
    com_prior_sd: float
    com_bound_m: float
    segment_prior_sd: float
    segment_bound: float
    marker_sd_m: float
    floor_tolerance_m: float
    slide_speed_mps: float
    max_marker_increase_m: float
    trust_region: float
    max_iterations: int
    tolerance: float
    eom_sd_bw: float
    soften: bool = True
    center: bool = True
    rate_ends: bool = True
    floor_z: float | None = None  # None: point forces act at the sole points; else at the floor under them (set in reconstruct)
    eom_weight: object = None  # (n_r, n_r) block-diagonal inverse covariance of the EOM residual (rows about the world origin), 1/BW²; None: isotropic eom_sd_bw
    fresh_jacobians: bool = False  # linearise the wrench afresh at every iteration (the split's loads: every load known)
    facet_heading: float = 0.0  # rad about the vertical from world x: the friction pyramid's first facet (the walking direction)
    known_loads: str = "free"  # what the feet's loads are: "measured" plates, the "split"'s per-foot loads, or "free" point forces
    eom_penalty_scale: float = 1.0  # the EOM penalty's factor over eom_weight's sds (the continuation's, in reconstruct)


def _parameter_prior_sd(S: _Settings, n_segments: int) -> np.ndarray:
    """Prior sds of the body parameters ``θ = [mass scale, trunk CoM offset (3, m), segment scale factors]``, in θ's order."""
    return np.r_[S.mass_prior_sd, np.full(3, S.com_prior_sd), np.full(n_segments, S.segment_prior_sd)]


@dataclass(frozen=True)
class _Problem:
    """The fixed pieces of one reconstruction.

    ``times`` (T,) s as given (uniform within 10 % of ``dt``, s); ``prob`` the markers' IK problem with ``targets``
    (T, M, 3) m and weights ``w`` (T, M); ``cprob`` an IK problem whose "markers" are every foot's sole contact points
    (P of them, foot ``sides[j]``'s at ``slices[j]``); ``D1`` (T, T) first differences, 1/s; ``spl`` the natural
    quintic spline's maps; ``BW`` body weight, N.
    """

    src: str
    times: np.ndarray
    dt: float
    nq: int
    prob: object
    targets: np.ndarray
    w: np.ndarray
    sides: tuple
    slices: tuple
    cprob: object
    D1: object
    spl: SplineDerivatives
    BW: float

    @property
    def T(self) -> int:
        return len(self.times)

    @property
    def interior(self) -> np.ndarray:
        """Frames 1..T-2, where the equations of motion are enforced."""
        return np.arange(1, self.T - 1)


def _setup(model, trial, kinematics, marker_weights) -> _Problem:
    """Check the inputs and build the marker and sole-point IK problems and the spline on the kinematics' frames."""
    src = trial.provenance.source if getattr(trial, "provenance", None) else "trial"
    floating_base_body(model)
    if tuple(kinematics.coordinate_names) != tuple(model.coordinate_names):
        raise InputFileError(f"{src}: the kinematics' coordinates are not the model's; solve them with this model")
    times = np.asarray(kinematics.times, float)
    T = len(times)
    if T < 5:
        raise InputFileError(f"{src}: the consistent reconstruction needs at least 5 frames, got {T}")
    dt = float((times[-1] - times[0]) / (T - 1))
    if np.max(np.abs(np.diff(times) - dt)) > 0.1 * dt:
        raise InputFileError(f"{src}: the consistent reconstruction needs uniformly sampled frames")
    rows = _trial_rows(np.asarray(trial.times, float), times)
    prob = IKProblem(model, trial.marker_names, marker_weights=marker_weights)
    targets, w = prob.targets(np.asarray(trial.p_WM, float)[rows])
    sides = tuple(model.contacts)
    specs, slices, n = [], [], 0
    for s in sides:
        c = model.contacts[s]
        specs += [MarkerSpec(f"__contact_{s}_{i}", b, np.asarray(p, float)) for i, (b, p) in enumerate(zip(c.point_bodies, c.p_BC))]
        slices.append(slice(n, n + len(c.point_bodies)))
        n += len(c.point_bodies)
    cprob = IKProblem(model.with_markers(specs), [m.name for m in specs])
    D1, _ = difference_operators(T, dt)
    spl = SplineDerivatives(T, dt)  # the derivatives OpenSim's ID takes of the written file
    BW = model.total_mass * STANDARD_GRAVITY
    return _Problem(src=src, times=times, dt=dt, nq=model.nq, prob=prob, targets=targets, w=w, sides=sides, slices=tuple(slices),
                    cprob=cprob, D1=D1, spl=spl, BW=BW)


class _PlateLoads(NamedTuple):
    """``on_plate`` (T, F) bool: foot ``j`` stands on a plate (its measured vertical force > 20 N) at frame ``t``;
    ``W_pl`` (T, 6) the plates' wrench about the world origin, [N·m moment; N force]; ``point_on_plate`` (T, P) bool:
    a sole point of a foot on a plate lies over a loaded plate (within :data:`gaitopt.grf.measured.BESIDE_PLATE_MARGIN_M`
    of its outline, at the input kinematics; every point of such a foot where the plates have no outline).  A foot on a
    plate whose points reach beyond the loaded plates (its heel behind the plate's edge: the plate reads part of its
    load) keeps the plate's load and gets free point forces at those points, as a foot beside the plates does."""

    on_plate: np.ndarray
    W_pl: np.ndarray
    point_on_plate: np.ndarray


def _known_plate_loads(model, kinematics, measured, pb: _Problem, plate_foot_distance_m, every_frame=False, plates=()) -> _PlateLoads:
    """Known plate loads per foot and frame.  ``every_frame`` (the split's loads, ``no_plate_loads="split"``): every
    foot's load is known at every frame, zero where it has none (no free point forces anywhere)."""
    T, dt, times, src = pb.T, pb.dt, pb.times, pb.src
    on_plate = np.zeros((T, len(pb.sides)), bool)
    W_pl = np.zeros((T, 6))
    if measured is not None:
        if len(measured.times) != T or np.max(np.abs(np.asarray(measured.times) - times)) > 0.01 * dt:
            raise InputFileError(f"{src}: the measured loads must be on the kinematics' frames (assign_plates_to_feet(..., times=kinematics.times))")
        for j, s in enumerate(pb.sides):
            if s not in measured.sides:
                continue
            k = measured.sides.index(s)
            on = measured.f_W[:, k, 2] > 20.0
            on_plate[:, j] = True if every_frame else on
            if every_frame:  # every frame's load counts (the CoP is undefined where the foot carries none)
                on = np.all(np.isfinite(measured.p_WCp[:, k]), axis=1) & np.any(measured.f_W[:, k] != 0.0, axis=1)
            f = measured.f_W[on, k]
            p = measured.p_WCp[on, k]
            W_pl[on, 3:] += f
            W_pl[on, :3] += np.cross(p, f)
            W_pl[on, 2] += np.nan_to_num(measured.free_moment[on, k])
        if not every_frame:
            _check_plates_under_feet(model, kinematics.q, measured, plate_foot_distance_m, src)
    side_of_point = np.concatenate([np.full(sl.stop - sl.start, j) for j, sl in enumerate(pb.slices)]) if pb.slices else np.zeros(0, int)
    point_on_plate = on_plate[:, side_of_point].copy()
    if measured is not None and not every_frame and plates and point_on_plate.any():
        point_on_plate &= _points_over_loaded_plates(pb, kinematics.q, plates, times)
    return _PlateLoads(on_plate, W_pl, point_on_plate)


def _points_over_loaded_plates(pb: _Problem, q, plates, times) -> np.ndarray:
    """(T, P) bool: each sole point lies over (within the margin of) a plate loaded at that frame, at coordinates ``q``;
    True at frames where no plate is loaded, and over a loaded plate without an outline (read from an OpenSim file)."""
    from gaitopt.grf.measured import BESIDE_PLATE_MARGIN_M, loaded_plate_distance

    pc, _ = pb.cprob.fk(np.asarray(q, float))
    d = loaded_plate_distance(times, pc[..., :2], plates)
    return (d <= BESIDE_PLATE_MARGIN_M) | np.isinf(d)


class _BodyParameters(NamedTuple):
    """The estimated body parameters θ = [mass scale − 1, trunk CoM offset (3,) m, segment factors − 1 ...]:
    ``dyn`` their wrench model, ``n_theta`` how many are estimated (0 or all), ``long_axis`` the trunk-frame
    axis whose CoM component is held (None: all three estimated)."""

    trunk: str
    dyn: _Dynamics
    long_axis: int | None
    n_theta: int


def check_segment_masses(model, segment_masses, *, measured: bool = True) -> tuple:
    """The bodies ``segment_masses`` names (:func:`reconstruct`'s option), refused as :func:`reconstruct` refuses them,
    so that a caller can check them before any work (:func:`gaitopt.pipeline.run` does, right after the model).

    Parameters
    ----------
    model : gaitopt.model.model.Model
    segment_masses : sequence of str, "all" or None
    measured : bool
        Whether the solve has measured loads (without them segment masses cannot be estimated).

    Returns
    -------
    tuple of str
        The bodies (empty for None).

    Raises
    ------
    ModelError
        A name that is not a body with mass of ``model``.
    MissingDataError
        Segment masses without measured loads.
    """
    if segment_masses is None:
        return ()
    if isinstance(segment_masses, str) and segment_masses == "all":
        segments = tuple(model.body_names)
    else:
        segments = tuple(segment_masses)
        bad = [b for b in segments if b not in model.body_names]
        if bad:
            raise ModelError(f"segment_masses (--segment-masses): {', '.join(bad)} are not bodies with mass of the model "
                             f"{model.name}; its bodies are {', '.join(model.body_names)}")
    if segments and not measured:
        raise MissingDataError("segment_masses (--segment-masses) needs measured loads (--grf measured|both): without plates the "
                               "contact forces absorb any segment mass and the dynamics cannot estimate it")
    return segments


def _body_parameters(model, kinematics, segment_masses, estimate_parameters, com_axes) -> _BodyParameters:
    """Which body parameters are estimated: the trunk, the segments with their own scale, the CoM axes."""
    trunk = trunk_body(model)
    segments = check_segment_masses(model, segment_masses)
    dyn = _Dynamics(model, trunk, segments if estimate_parameters else ())
    if com_axes not in ("horizontal", "all"):
        raise ValueError(f"com_axes must be 'horizontal' or 'all', got {com_axes!r}")
    long_axis = None
    if com_axes == "horizontal":
        m_tr0, c_tr0, _ = model.body_inertia(trunk)
        P_ax = model.points_positions(np.asarray(kinematics.q, float), [trunk] * 4, np.vstack([c_tr0, c_tr0 + np.eye(3)]))
        up = -np.asarray(model.gravity_W, float) / np.linalg.norm(model.gravity_W)
        long_axis = int(np.argmax(np.abs(np.mean((P_ax[:, 1:] - P_ax[:, :1]) @ up, axis=0))))
    n_theta = 4 + len(dyn.segments) if estimate_parameters else 0
    return _BodyParameters(trunk, dyn, long_axis, n_theta)


def _unestimated_parameter_weight(model, pb: _Problem, par: _BodyParameters, q, S: _Settings, X):
    """Inverse covariance (1/BW², block diagonal 6x6 per interior frame) of the EOM residual when the body parameters
    are not estimated (no measured loads): ``Σ_t = eom_sd² I + Σ_k σ_k² w_tk w_tkᵀ``, with ``w_tk`` the wrench's
    derivative (BW, BW·m) with respect to each body's own mass scale (prior sd ``segment_prior_sd``) and to the trunk
    CoM offset (``com_prior_sd`` per axis), at the input kinematics.  Without plates the generic model's segment
    masses and trunk CoM are uncertain by their prior, and nothing in the data can correct them: the floating-base
    equations hold only to within what that uncertainty allows, and demanding more (0.1 % BW) lets a few mm of
    correction, at high frequency, carry the model's error into the forces.  ``Σ_t`` is taken about the floor under the
    pelvis (``X``, :func:`_moment_point_change`) and returned as the weight of the rows about the world origin,
    ``Xᵀ Σ_t⁻¹ X``."""
    dyn = _Dynamics(model, par.trunk, tuple(b for b in model.body_names if model.body_inertia(b)[0] > 0))
    qd, qdd = pb.spl.derivatives(q)
    JT = dyn.floating_map(model, q)
    W = dyn.wrench(model, pb.times, q, qd, qdd, JT=JT)
    Wth = dyn.parameter_jacobian(model, np.zeros(4 + len(dyn.segments)), q, W, qd, qdd, JT=JT)[pb.interior] / pb.BW
    sd = np.r_[0.0, np.full(3, S.com_prior_sd), np.full(len(dyn.segments), S.segment_prior_sd)]
    G = np.einsum("tij,tjk->tik", X, Wth * sd)  # (n, 6, 4 + K), about the pelvis origin
    Cov = np.einsum("tik,tjk->tij", G, G) + S.eom_sd_bw**2 * np.eye(6)
    return sp.block_diag(list(np.einsum("tki,tkl,tlj->tij", X, np.linalg.inv(Cov), X)), format="csr")


def _moment_point_change(model, q, floor) -> np.ndarray:
    """Per frame of ``q`` (n, nq), ``X`` (n, 6, 6) taking a wrench ``[m; f]`` about the world origin (as the EOM rows
    are written) to the same wrench about the point on the floor (height ``floor``, m: the input kinematics' lowest
    sole point, median over the frames, so that plates present or not weigh the same) under the floating base's
    origin (the pelvis'): ``m_P = m_O − p_WP × f``.  The EOM residual's sd (``eom_sd_bw``, BW and BW·m) is meant about that
    point, where a moment sd of 0.1 %BW·m is a 1 mm shift of the whole body's CoP and the residual's weight is the
    same for any lab origin and orientation (``Xᵀ Σ⁻¹ X``).  About the world origin, the same residual force weighed
    more the further the lab's origin lay from the subject: PiG_Motion3_FF re-expressed in a lab turned 37° with its
    origin 5.8 m away gave a residual moment of 3.3 against 1.5 N·m and hip moments up to 50 N·m apart.  About the
    pelvis itself (1 m higher) subject01_walk1's solve with its plates stalled short of stationarity (predicted
    decrease 0.13 after 18 iterations): the floor is where the labs' origins, and the EOM rows' tuning, lay."""
    p = model.points_positions(q, [model.floating_base_body()], np.zeros((1, 3)))[:, 0]
    p[:, 2] = floor
    X = np.broadcast_to(np.eye(6), (len(p), 6, 6)).copy()
    X[:, :3, 3:] = -skew(p)
    return X


class _AccelerationWeights(NamedTuple):
    """``fc`` the cut-off, Hz; ``held`` (nq,) coordinates the markers do not observe, held at the input; ``free`` (nq,)
    coordinates the solve moves; ``P_acc`` (T·nq, T·nq) the acceleration penalty on the correction, per m² of marker error; ``jerk`` whether it has the jerk term."""

    fc: float
    held: np.ndarray
    free: np.ndarray
    P_acc: object
    jerk: bool = False


def _acceleration_weights(pb: _Problem, q, fc, jerk: bool = False) -> _AccelerationWeights:
    """Acceleration weights: as trajectory IK, from the marker information per coordinate; ``jerk``: plus the jerk term
    whose corner is the same cut-off (``reconstruct(..., jerk_rolloff=True)``)."""
    T, dt = pb.T, pb.dt
    free = pb.prob.free.copy()
    _, J0 = pb.prob.fk(q)
    info_q = np.einsum("tm,tmki,tmki->i", pb.w, J0, J0) / T
    # A coordinate the markers do not observe (less information than one unit-weight marker 1 cm from
    # its axis) would be a free lever for the dynamics: hold it at the input trajectory.
    held = free & (info_q < UNOBSERVED_INFORMATION)
    free &= ~held
    lam = np.where(free, acceleration_weights(np.maximum(info_q, 1e-12), dt, min(float(fc), 0.45 / dt)), 0.0)
    Dd = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(T - 2, T))
    P_acc = sp.kron((Dd.T @ Dd).tocsr(), sp.diags(lam)).tocsc()
    if jerk and T > 3:
        # λ|Δ²x|² ≈ λΔt⁴|ẍ|²; the jerk term λ/(ω_c Δt)²·|Δ³x|² ≈ λΔt⁴|x⃛|²/ω_c² equals it at ω = ω_c and grows as ω⁶ beyond
        wc = 2.0 * np.pi * min(float(fc), 0.45 / dt)
        D3 = sp.diags([-1.0, 3.0, -3.0, 1.0], [0, 1, 2, 3], shape=(T - 3, T))
        P_acc = (P_acc + sp.kron((D3.T @ D3).tocsr(), sp.diags(lam / (wc * dt) ** 2))).tocsc()
    return _AccelerationWeights(fc, held, free, P_acc, bool(jerk and T > 3))


@dataclass(frozen=True)
class _Contacts:
    """Contact state and floor at the input kinematics.

    ``contact_state(q)`` detects contacts for coordinates ``q`` (T, nq); ``floor`` m; ``v_g`` (3,) m/s the floor's
    velocity (a treadmill belt; zero overground); ``active`` (T, P) the sole points in contact; ``rest`` (P,) m each
    point's rest height above the floor; ``side_of_point`` (P,) the foot index of each point.
    """

    contact_state: Callable
    floor: float
    v_g: np.ndarray
    active: np.ndarray
    rest: np.ndarray
    side_of_point: np.ndarray
    pc_in: np.ndarray = None

    @property
    def P_n(self) -> int:
        return len(self.side_of_point)


def _contact_setup(model, trial, measured, pb: _Problem, pl: _PlateLoads, q, plate_foot_distance_m) -> _Contacts:
    """Contact state and floor."""
    times, spl, slices, T = pb.times, pb.spl, pb.slices, pb.T

    def contact_state(qk):
        qd, qdd = spl.derivatives(qk)
        kin_k = Kinematics(times=times, coordinate_names=model.coordinate_names, q=qk, qd=qd, qdd=qdd, derivative_method="consistent")
        # The hysteresis rule alone (release_rising=False): here the forces of a point in contact may go to zero,
        # so a contact held a little long costs nothing, while one ended early (a model whose foremost sole point
        # lies behind the true toe rises while the toe still pushes) removes the push-off impulse the equations of
        # motion then take from the kinematics: running, Rajagopal model, no plates, per-foot vertical 70.2 vs
        # 26.6 %BW with the rule (studies/consistency_study.py --no-plates).
        return detect_contacts(model, kin_k, plates=trial.forceplates, release_rising=False)

    cs = contact_state(q)
    floor = float(cs.floor_height)
    pc0, _ = pb.cprob.fk(q)
    if measured is not None:
        _check_loads_under_feet(times, pc0, slices, pb.sides, measured, pl.on_plate, pb.BW, plate_foot_distance_m, pb.src)
    v_g = estimate_ground_velocity([pc0[:, sl] for sl in slices], [np.asarray(pb.D1 @ pc0[:, sl].reshape(T, -1)).reshape(T, -1, 3) for sl in slices])
    if not np.any(np.asarray(cs.info["ground_velocity"], float)[:2]):
        # the detection's treadmill test (the body stays in place while the stance feet move) found a still floor:
        # the stance feet's median velocity is then kinematic error (3 cm/s on PiG_Motion3_FF, in a direction that
        # turned with neither the lab nor the walk), not a belt the points in contact would have to move with
        v_g = np.zeros(3)
    active = np.concatenate([np.asarray(a, bool) for a in cs.point_active], axis=1)  # (T, P)
    rest = np.concatenate([np.asarray(r, float).reshape(-1) for r in cs.rest_offset])  # (P,)
    side_of_point = np.concatenate([np.full(sl.stop - sl.start, j) for j, sl in enumerate(slices)])
    return _Contacts(contact_state, floor, v_g, active, rest, side_of_point, pc0)


class _Solution(NamedTuple):
    """The SQP's end point: ``q`` (T, nq), point forces ``f_pts`` (T, P, 3) N, ``theta`` the body parameters, the contact
    state ``active`` (T, P), the per-iteration ``history``, ``nf`` the last QP's number of point-force variables."""

    q: np.ndarray
    f_pts: np.ndarray
    theta: np.ndarray
    active: np.ndarray
    history: list
    nf: int
    converged: bool
    theta_cov: np.ndarray | None = None
    continuation: dict | None = None  # the penalty continuation's record, when reconstruct ran one


def _iterate(model, pb: _Problem, pl: _PlateLoads, par: _BodyParameters, acc: _AccelerationWeights, con: _Contacts,
             S: _Settings, q, measured, progress=None) -> _Solution:
    """The SQP iteration: one QP per iteration for the step of all frames, a backtracking line search on the true
    (nonlinear) cost, then contact re-detection; stops at a stationary point (module docstring, "Convergence")."""
    T, BW, P_n, dyn, n_theta = pb.T, pb.BW, con.P_n, par.dyn, par.n_theta
    theta = np.zeros(4 + len(dyn.segments))
    q_in = q.copy()
    g_in = None
    if S.center:  # the marker gradient at the input: the input is the kinematic prior's mean (see _cost)
        pm_in, Jm_in = pb.prob.fk(q_in)
        g_in = np.einsum("tm,tmki,tmk->ti", pb.w, Jm_in, pm_in - pb.targets).reshape(-1) / S.marker_sd_m**2
    f_pts = np.zeros((T, P_n, 3))  # N
    active = con.active
    history = []
    converged = False
    jac = None
    released = np.zeros((T, P_n), bool)
    changed_prev = True
    n_redetect = 0
    stale_failed = False  # the last line search found no decrease with kept wrench Jacobians
    radius = S.trust_region  # the trust region, grown while the model predicts the true decrease well
    n_no_descent = 0
    reuse = _Reuse()  # this solve's: the last banded layout, a QP's matrices for its correction
    for it in range(S.max_iterations):
        # Fresh Jacobians while the steps are large; then they are kept (the residual is always
        # evaluated exactly, so the iteration still converges to a point satisfying the equations).
        relinearise = jac is None or stale_failed or S.fresh_jacobians or (history and history[-1]["step"] > RELINEARISE_STEP)
        lin = _linearise(pb, par, theta, q, None if relinearise else jac)
        jac = lin.jac
        use = active & ~pl.point_on_plate & ~released
        # The held facets are keyed by force-variable index, which any change of the free points renumbers (a new
        # contact set, or a point released by the last step without one): start those QPs with none held.
        if it == 0 or changed_prev or not np.array_equal(use, use_prev):
            facet_set = set()  # (force variable, pyramid facet) held on the facet
        use_prev = use
        f_pts = np.where(use[..., None], f_pts, 0.0)  # the current point of this QP: forces only where it has variables
        lay = _layout(pb, use, n_theta)
        Hmat, gvec = _cost(pb, lin, lay, acc, par, S, theta, q, q_in, g_in)
        Aeom, rhs = _eom_constraints(pb, lin, lay, active, f_pts, pl.W_pl, n_theta, S.floor_z)
        Hmat, gvec, contact_cost = _contact_penalties(pb, lin, lay, con, active, S, Hmat, gvec)
        x, n_as, theta_cov, settled, n_ip = _solve_active_set(pb, lay, Hmat, gvec, Aeom, rhs, acc.free, facet_set, theta, q, par, S, measured, it,
                                                        f_pts[use] / BW, reuse=reuse)
        nf = lay.nf
        merit = _Merit(pb, lay, acc, par, con, S, active, use, pl.W_pl, q_in, g_in, Hmat, gvec, Aeom, rhs)
        phi0, _ = merit.value(q, f_pts, theta)
        correction = None
        if S.fresh_jacobians and not nf and not n_theta:  # every load known: the QP is the Gauss-Newton model of merit (round six)
            def correction(p_s, q_s, _lay=lay, _H=Hmat, _g=np.zeros_like(gvec), _A=Aeom, _fs=set(facet_set), _it=it):
                return _solve_active_set(pb, _lay, _H, _g, _A, p_s, acc.free, set(_fs), theta, q_s, par, S, measured, _it, None,
                                         reuse=reuse)[0][:_lay.off_r]
        q_new, f_new, theta_new, dq, alpha, ls = _take_step(pb, lay, x, use, released, q, f_pts, theta, n_theta, S, merit, phi0, radius,
                                                            correction=correction, rhs=rhs)
        reuse.qp = None  # kept only from a QP to its correction's: not through the next linearisation (peak memory)
        predicted = ls["predicted_decrease"]
        step = float(np.max(np.abs(dq)))
        if ls["accepted"]:
            q, f_pts, theta = q_new, f_new, theta_new
            stale_failed, n_no_descent = False, 0
            # Trust-region update (Nocedal & Wright 2006, Alg. 4.1): a step cut by the region whose true decrease is at
            # least 3/4 of the model's doubles it (at most TRUST_REGION_GROWTH times the given one); a poor or shortened
            # step halves it, never below the given ``trust_region``.
            if ls["ratio"] >= 0.75 and ls["trust_limited"]:
                radius = min(2.0 * radius, TRUST_REGION_GROWTH * S.trust_region)
            elif ls["ratio"] < 0.25 or ls["trials"] > 1:
                radius = max(0.5 * radius, S.trust_region)
        else:  # no decrease along the QP's direction: stay; with kept Jacobians, linearise afresh and try again
            stale_failed = not relinearise
            n_no_descent += 1
        eom = ls["eom"] if ls["accepted"] else merit.value(q, f_pts, theta)[1]
        rf = float(np.sqrt(np.mean(np.sum(eom[:, 3:] ** 2, axis=1)))) / BW
        rm = float(np.sqrt(np.mean(np.sum(eom[:, :3] ** 2, axis=1)))) / BW
        eom_sd_rms = merit.eom_whitened_rms(eom)
        # contact re-detection: kinematics plus load
        changed = False
        if n_redetect < 3 and ls["accepted"]:
            act_new = _redetect(con, q, f_pts, released, BW)
            changed = bool(np.any(act_new != active))
            if changed:
                n_redetect += 1
                active = act_new
        changed_prev = changed
        t_max, c_max = np.unravel_index(int(np.argmax(np.abs(dq))), dq.shape)
        history.append({"iteration": it + 1, "step": step, "step_coordinate": model.coordinate_names[c_max], "step_time_s": float(pb.times[t_max]), "eom_force_rms_bw": rf, "eom_moment_rms_bw_m": rm, "contact_changed": changed,
                        "contact_misfit": contact_cost, "qp_status": "solved", "active_set_solves": n_as, "interior_point_iterations": n_ip, "step_scale": alpha,
                        "cost": float(phi0), "predicted_decrease": float(predicted), "actual_decrease": float(ls["actual_decrease"]),
                        "line_search_steps": ls["trials"], "trust_region": radius, "qp_settled": bool(settled), "qp_segment_minimum": float(ls["t_model"]), "eom_residual_sd": eom_sd_rms, "jacobians_fresh": bool(relinearise),
                        "corrected": bool(ls.get("corrected", False))})
        if progress is not None:
            progress(it + 1, S.max_iterations)
        # Converged (module docstring, "Convergence and failure"): the contact set settled, the equations of motion met
        # to their stated tolerance, and the current point stationary -- the exactly solved QP around it predicts a
        # decrease of the cost (½χ²) below STATIONARITY, or its whole step, taken in full, is below ``tolerance``.
        stationary = _segment_minimum_is_full(ls) and (
            (settled and predicted <= STATIONARITY) or (ls["accepted"] and ls["full_step"] < S.tolerance and alpha >= 1.0))
        if not changed and stationary:
            if eom_sd_rms <= EOM_RESIDUAL_SD_LIMIT * np.sqrt(S.eom_penalty_scale):  # the limit in the unscaled sds
                converged = True
            break  # stationary with the equations of motion off: the data cannot be balanced (reported by the caller)
        if n_no_descent >= 2:
            break  # no descent even with fresh Jacobians: reported by the caller
    return _Solution(q, f_pts, theta, active, history, nf, converged, theta_cov)


def _segment_minimum_is_full(ls) -> bool:
    """The QP's own solution is the model's minimum along its direction (a necessary condition for an exact QP)."""
    return ls["t_model"] >= 1.0


class _Merit:
    """The SQP's true objective at any point of the current QP's problem (contact set, free points and weights fixed):
    the QP's own cost terms evaluated without linearisation -- markers and the correction's smoothness (with the
    input's marker gradient, ``kinematic_prior="input"``), force and parameter priors, the nonlinear EOM residual under
    its weight, the contact penalties at the new sole-point positions.  The QP is its Gauss-Newton model at the
    current point (same gradient, Hessian without second derivatives of the residuals), so the QP's step is a descent
    direction for it and its predicted decrease ``m(x₀) − m(x)`` bounds the step's length in the Hessian's metric.
    All terms are ½·χ² (negative log posterior up to a constant)."""

    def __init__(self, pb, lay, acc, par, con, S, active, use, W_pl, q_in, g_in, Hmat, gvec, Aeom, rhs):
        self.pb, self.lay, self.acc, self.par, self.con, self.S = pb, lay, acc, par, con, S
        self.active, self.use, self.W_pl, self.q_in, self.g_in = active, use, W_pl, q_in, g_in
        Nx = lay.off_r
        self.Hx = Hmat[:Nx, :Nx].tocsr()
        self.gx = gvec[:Nx]
        self.Ae = Aeom[:, :Nx].tocsr()
        self.rhs = rhs
        self.W_r = Hmat[lay.off_r:, lay.off_r:].tocsr()
        self.Hff = Hmat[lay.off_f:lay.off_th, lay.off_f:lay.off_th].tocsr() if lay.nf else None
        # contact penalty rows: which point-frames and their weights (those of _contact_penalties)
        self.t_h, self.p_h, self.t_s, self.p_s, s_h, ss = _contact_rows(con, active, S, pb.dt)
        self.iw_h, self.iw_s = 1.0 / s_h**2, 1.0 / ss**2

    def model(self, x):
        """The QP's cost at ``x`` (without its residual block; the residual is ``rhs − A x``)."""
        r = self.rhs - self.Ae @ x
        return 0.5 * x @ (self.Hx @ x) + self.gx @ x + 0.5 * r @ (self.W_r @ r)

    def x_of(self, f_pts):
        """The QP's variables at the current coordinates with point forces ``f_pts`` (T, P, 3) N."""
        x0 = np.zeros(self.lay.off_r)
        if self.lay.nf:
            x0[self.lay.off_f:self.lay.off_th] = (f_pts[self.use] / self.pb.BW).reshape(-1)
        return x0

    def value(self, q, f_pts, theta):
        """The true cost at ``q`` (T, nq), ``f_pts`` (T, P, 3) N, ``theta``; and the EOM residual (T−2, 6) N, N·m."""
        pb, S, con, par = self.pb, self.S, self.con, self.par
        sm2 = 1.0 / S.marker_sd_m**2
        pm = pb.prob.fk(q, jacobian=False)
        e_m = np.where(pb.w[..., None] > 0, pm - pb.targets, 0.0)
        c = 0.5 * sm2 * float(np.einsum("tm,tmk,tmk->", pb.w, e_m, e_m))
        e = (q - self.q_in).reshape(-1)
        c += 0.5 * sm2 * float(e @ (self.acc.P_acc @ e))
        if self.g_in is not None:
            c -= float(self.g_in @ e)
        if self.Hff is not None:
            fv = (f_pts[self.use] / pb.BW).reshape(-1)
            c += 0.5 * float(fv @ (self.Hff @ fv))
        n_theta = par.n_theta
        if n_theta:
            sd = _parameter_prior_sd(S, len(par.dyn.segments))[:n_theta]
            c += 0.5 * float(np.sum((theta[:n_theta] / sd) ** 2))
        eom = _eom_residual(par.dyn, par.dyn.model(theta), pb.times, q, pb.spl, pb.cprob, f_pts, self.W_pl, S.floor_z)[pb.interior]
        r = (eom / pb.BW).reshape(-1)
        c += 0.5 * float(r @ (self.W_r @ r))
        pc = pb.cprob.fk(q, jacobian=False)
        d_h = con.floor + con.rest[self.p_h] - pc[self.t_h, self.p_h, 2]
        c += 0.5 * float(np.sum(self.iw_h * d_h**2))
        if len(self.t_s):
            d_s = con.v_g[:2] * pb.dt - (pc[self.t_s, self.p_s, :2] - pc[self.t_s - 1, self.p_s, :2])
            c += 0.5 * float(np.sum(self.iw_s[:, None] * d_s**2))
        return c, eom

    def eom_whitened_rms(self, eom):
        """RMS of the EOM residual (T−2, 6) N in its own standard deviations (the penalty's weight)."""
        r = (eom / self.pb.BW).reshape(-1)
        return float(np.sqrt(max(0.0, r @ (self.W_r @ r)) / max(1, len(r))))


#: Sufficient decrease (Armijo) fraction of the line search: the accepted step decreases the true cost by at least
#: this fraction of the decrease the QP predicts for it (Nocedal & Wright 2006, ch. 3: 1e-4 is customary).
ARMIJO = 1e-4
#: Predicted decrease of the true cost (½χ²) below which the current point is stationary (module docstring).
STATIONARITY = 1e-2
#: Largest trust region, as a multiple of the given ``trust_region``, the update grows it to.
TRUST_REGION_GROWTH = 8.0
#: Halvings of the step before the line search gives up.
MAX_BACKTRACKS = 12
#: Largest RMS of the EOM residual, in its own standard deviations (``eom_sd_bw`` or, without plates, the propagated
#: parameter prior), at a converged point: 10, i.e. 1 %BW with the default ``eom_sd_bw`` of 0.1 %BW -- the residual-force
#: RMS limit of issue 14's targets (after Hicks et al. 2015); a stationary point with more is data the motion cannot
#: balance.  (Three sds was tried: the running trial's stationary point keeps 3.0, 0.6 %BW.)
EOM_RESIDUAL_SD_LIMIT = 10.0
#: Most penalty-continuation solves after a first solve stationary off the equations of motion (reconstruct).
CONTINUATION_STEPS = 2


def _take_step(pb: _Problem, lay: _Layout, x, use, released, q, f_pts, theta, n_theta, S: _Settings, merit: "_Merit", phi0, radius=None,
               correction=None, rhs=None):
    """Apply the QP's step ``x``: points that would pull are released (``released`` updated in place), the step is
    scaled into the trust region (forces are not), then shortened until the true cost decreases (Armijo, on
    ``merit``).  Returns the new q, point forces (N), theta, the step dq, its scale and the line search's record.

    ``correction(b, q_s)`` (every load known: no point forces): the QP's answer, without its gradient, for the EOM
    residual ``b`` around the coordinates ``q_s`` -- the second-order correction of a first step whose true decrease is
    poor (:func:`_second_order_correction`); ``rhs`` the QP's EOM right-hand side."""
    T, nq, BW, P_n = pb.T, pb.nq, pb.BW, use.shape[1]
    nf, nx, off_f, off_th, off_r = lay.nf, lay.nx, lay.off_f, lay.off_th, lay.off_r
    # pulling points leave contact (complementarity: no adhesion)
    x = x.copy()
    if nf:
        F3 = x[off_f:off_th].reshape(nf, 3)
        pull = np.zeros((T, P_n), bool)
        pull[use] = F3[:, 2] < -1e-9
        released |= pull
        F3[pull[use]] = 0.0  # (x's view) their force is zero
    xs = x[:off_r]
    x0 = merit.x_of(f_pts)
    m0 = merit.model(x0)
    # Trust region: damp a step that would leave the linearisation's range.
    smax = float(np.max(np.abs(xs[:nx]))) if nx else 0.0
    radius = S.trust_region if radius is None else radius
    alpha = min(1.0, radius / smax) if smax > 0 else 1.0

    def point(xt):
        dq = xt[:nx].reshape(T, nq)
        f_t = np.zeros((T, P_n, 3))
        f_t[use] = xt[off_f:off_th].reshape(nf, 3) * BW
        f_t[released] = 0.0
        th = theta.copy()
        if n_theta:
            th[:n_theta] += xt[off_th:off_r]
        return q + dq, f_t, th, dq

    # The model along the segment from the current point to the QP's solution (both feasible: the segment is): exact,
    # m(x0 + t p) = m0 + a t + b t²/2.  Its minimiser t_m on [0, 1] is 1 when the QP is solved exactly (its solution is
    # the model's minimiser over the feasible set); smaller when the active set stopped short of the optimum.
    p = xs - x0
    m1 = merit.model(xs)
    mh = merit.model(x0 + 0.5 * p)
    b = 8.0 * (m1 - 2.0 * mh + m0) / 2.0  # m1 = m0 + a + b/2, mh = m0 + a/2 + b/8
    a = m1 - m0 - b / 2.0
    t_m = 1.0 if a < 0 and b <= 0 else (min(1.0, max(0.0, -a / b)) if a < 0 else 0.0)
    shortfall = max(0.0, (m1 - m0) - (a * t_m + 0.5 * b * t_m**2))  # the QP's answer above the segment's best point
    if shortfall <= 0.1 * STATIONARITY:
        t_m = 1.0  # (rounding: the QP's own solution is the segment's minimum)
    predicted_full = max(0.0, -(a * t_m + 0.5 * b * t_m**2))
    # First candidate: coordinates and parameters scaled into the trust region, forces at the QP's (they enter the
    # model linearly), when the QP was solved to its minimum; then points on the segment, from the model's minimiser
    # (within the trust region) halving.
    cand = []
    if alpha < 1.0 and t_m >= 1.0:
        x_tr = xs.copy()
        x_tr[:off_f] *= alpha
        x_tr[off_th:] *= alpha
        cand.append((alpha, x_tr))
    t = min(alpha, t_m)
    for _ in range(MAX_BACKTRACKS if t > 0 else 0):
        cand.append((t, x0 + t * p))
        t *= 0.5
    record = {"t_model": t_m, "full_step": float(np.max(np.abs(p[:nx]))) if nx else 0.0, "accepted": False, "predicted_decrease": predicted_full, "actual_decrease": 0.0, "trials": 0, "eom": None}
    last = None
    for k, (sc, xt) in enumerate(cand):
        qn, fn, thn, dq = point(xt)
        pred = m0 - merit.model(xt)
        if k == 0 and alpha < 1.0 and t_m >= 1.0 and pred <= 0.0:
            continue  # the mixed step is not a model decrease: the segment only
        phi, eom = merit.value(qn, fn, thn)
        record["trials"] = k + 1
        last = (dq, sc)
        ok = phi0 - phi >= ARMIJO * max(pred, 0.0) and phi < phi0 + 1e-12 * abs(phi0) and pred > 0.0
        if k == 0 and correction is not None and pred > 0.0 and (not ok or phi0 - phi < 0.75 * pred):
            soc = _second_order_correction(pb, lay, merit, correction, rhs, q, f_pts, theta, x0, xt, m0, phi0, phi if ok else np.inf, eom)
            if soc is not None:
                qn, phi, eom, dq, pred, t_c, pc_ratio = soc
                record.update(trials=k + 1, accepted=True, actual_decrease=phi0 - phi, eom=eom, ratio=(phi0 - phi) / pred,
                              trust_limited=bool(alpha < 1.0 and sc >= alpha and alpha <= t_m), corrected=True, correction_size=pc_ratio,
                              correction_scale=t_c)
                return qn, fn, thn, dq, sc * t_c, record
        if ok:
            record.update(accepted=True, actual_decrease=phi0 - phi, eom=eom, ratio=(phi0 - phi) / pred, trust_limited=bool(alpha < 1.0 and sc >= alpha and alpha <= t_m))
            return qn, fn, thn, dq, sc, record
        if pred <= 1e-12 * max(1.0, abs(phi0)):
            break  # the model predicts nothing more along the segment
    dq, sc = last if last is not None else (point(x0)[3], 0.0)  # no decrease: the point stays
    return q, f_pts, theta, dq, sc, record


def _second_order_correction(pb, lay, merit, correction, rhs, q, f_pts, theta, x0, xt, m0, phi0, phi_t, eom1):
    """A second-order correction of the step ``p = xt − x0`` (no point forces; Nocedal & Wright 2006, sec. 18.3 and
    Transtrum & Sethna 2012's geodesic acceleration): the EOM residual's remainder along it, ``b = r(x + p) − (r₀ − A p)``
    (whitened as the QP's, mostly the bilinear ``∂M/∂q·dq·dq̈`` term, module docstring round six), is cancelled in the
    least-squares sense of the same QP by ``p_c`` (its answer for residual ``b``, without gradient), and the curve
    ``x + s p + s² p_c`` is searched at s = 1, ½, ¼, ⅛ for a point whose decrease is at least a quarter of the
    Gauss-Newton model's for ``s p`` (else the best better than ``phi_t``, the plain step's cost; ``eom1`` its EOM
    residual).  Returns (q, cost, EOM residual, dq, predicted decrease, s, |p_c|/|p|) or None."""
    nx, BW = lay.nx, pb.BW
    p = xt - x0
    dq1 = p[:nx].reshape(q.shape)
    b = -(eom1 / BW).reshape(-1) - (rhs - merit.Ae @ p)
    pc = correction(b, q + dq1)
    best = None
    for s_ in (1.0, 0.5, 0.25, 0.125):
        dqs = (s_ * p + s_ * s_ * pc)[:nx].reshape(q.shape)
        if np.any(q + dqs < pb.prob.lower - 1e-12) or np.any(q + dqs > pb.prob.upper + 1e-12):
            continue
        pred = m0 - merit.model(x0 + s_ * p)
        if pred <= 0.0:
            break
        phis, eoms = merit.value(q + dqs, f_pts, theta)
        if phis < min(phi_t, phi0) and phi0 - phis >= ARMIJO * pred and (best is None or phis < best[1]):
            best = (q + dqs, phis, eoms, dqs, pred, s_)
            if phi0 - phis >= 0.25 * pred:
                break
    if best is None:
        return None
    return best + (float(np.linalg.norm(pc[:nx]) / max(np.linalg.norm(p[:nx]), 1e-300)),)


def _redetect(con: _Contacts, q, f_pts, released, BW):
    """The sole points in contact (T, P) at ``q``: detected from the kinematics, or carrying load, and not released."""
    with warnings.catch_warnings():
        # what the detection finds about the feet (a sole point resting too high) it said at the input kinematics
        # (_contacts); at every iterate again, with slightly other numbers, it would repeat it once per iteration
        warnings.simplefilter("ignore")
        cs_new = con.contact_state(q)
    act_new = np.concatenate([np.asarray(a, bool) for a in cs_new.point_active], axis=1)
    act_new |= np.linalg.norm(f_pts, axis=2) > 1e-3 * BW
    act_new &= ~released
    return act_new


class _Linearisation(NamedTuple):
    """The equations of motion and the kinematics linearised at the current point: ``W`` (T, 6) the required wrench,
    ``jac`` its per-frame Jacobians in (q, q̇, q̈), ``Wth`` (T, 6, n_theta) in θ; marker positions ``pm`` (T, M, 3) and
    Jacobians ``Jm``; sole points ``pc`` (T, P, 3) and ``Jc``."""

    W: np.ndarray
    jac: tuple
    Wth: np.ndarray
    pm: np.ndarray
    Jm: np.ndarray
    pc: np.ndarray
    Jc: np.ndarray


def _linearise(pb: _Problem, par: _BodyParameters, theta, q, jac) -> _Linearisation:
    """Linearise at ``q``, ``theta``; ``jac`` the wrench Jacobians to keep (None: evaluated afresh)."""
    dyn, n_theta = par.dyn, par.n_theta
    mdl = dyn.model(theta)
    qd, qdd = pb.spl.derivatives(q)
    if jac is None:  # the Jacobians' own base evaluation gives the wrench and the pelvis maps (the same calls, once)
        jac, W, JT_it = dyn.jacobians_and_base(mdl, pb.times, q, qd, qdd)
    else:
        JT_it = dyn.floating_map(mdl, q)
        W = dyn.wrench(mdl, pb.times, q, qd, qdd, JT=JT_it)
    # (without estimated parameters -- no plates -- their wrench columns are not needed: the trunk CoM's was 16 % of
    # the split mode's solve time)
    Wth = dyn.parameter_jacobian(mdl, theta, q, W, qd, qdd, JT=JT_it)[:, :, :n_theta] if n_theta else np.zeros((len(q), 6, 0))
    if n_theta and par.long_axis is not None:
        Wth[:, :, 1 + par.long_axis] = 0.0  # held at its prior (0): not estimated
    pm, Jm = pb.prob.fk(q)
    pc, Jc = pb.cprob.fk(q)
    return _Linearisation(W, jac, Wth, pm, Jm, pc, Jc)


class _Layout(NamedTuple):
    """The QP's variables x: dq (T*nq), dc (n_c*nq: the step of the spline coefficients, dq = B0 dc, E dc = 0),
    f (nf*3, in BW), dtheta (n_theta), r (the EOM residual, in BW, n_r); the QP eliminates dq (x = Z y).
    ``fidx`` (T, P) the force variable of each point, -1 for none."""

    fidx: np.ndarray
    nf: int
    nx: int
    off_c: int
    off_f: int
    off_th: int
    off_r: int
    n_r: int
    N: int


def _layout(pb: _Problem, use, n_theta) -> _Layout:
    """The QP's variable offsets for the points ``use`` (T, P) that get a force variable."""
    T, nq, P_n = pb.T, pb.nq, use.shape[1]
    fidx = -np.ones((T, P_n), int)
    fidx[use] = np.arange(int(use.sum()))
    nf = int(use.sum())
    nx = T * nq
    off_c = nx
    off_f = off_c + pb.spl.n * nq
    off_th = off_f + 3 * nf
    off_r = off_th + n_theta
    n_r = 6 * len(pb.interior)
    N = off_r + n_r
    return _Layout(fidx, nf, nx, off_c, off_f, off_th, off_r, n_r, N)


def _cost(pb: _Problem, lin: _Linearisation, lay: _Layout, acc: _AccelerationWeights, par: _BodyParameters, S: _Settings,
          theta, q, q_in, g_in=None):
    """The QP's cost (Hessian, gradient): markers, acceleration of the correction, forces, priors, EOM residual."""
    T, n_c, nq, nf, n_theta, n_r, fidx = pb.T, pb.spl.n, pb.nq, lay.nf, par.n_theta, lay.n_r, lay.fidx
    sm2 = 1.0 / S.marker_sd_m**2
    # Force magnitude and rate regularisation (per BW², against the marker term), in the ratio of the split's own
    # distribution prior (gaitopt.grf.split_wrench: ε|f|² + (τ_s/Δt)²|Δf|², ε = 1e-4, τ_s = 10 ms): where the
    # dynamics leave the split between points and feet open (double stance), the load moves from one foot to the other
    # as in the split, smoothly over about τ_s, not by the minimum-norm share at every frame.
    eps_f = 1e-3
    eps_r = eps_f * (DEFAULT_SMOOTHNESS_TIME / pb.dt) ** 2 / _SPLIT_REGULARIZATION
    H_m = np.einsum("tm,tmki,tmkj->tij", pb.w, lin.Jm, lin.Jm) * sm2
    g_m = np.einsum("tm,tmki,tmk->ti", pb.w, lin.Jm, lin.pm - pb.targets) * sm2
    Hq = sp.block_diag(list(H_m), format="csc") + acc.P_acc * sm2
    gq = g_m.reshape(-1) + (acc.P_acc @ (q - q_in).reshape(-1)) * sm2
    if g_in is not None:
        gq = gq - g_in
    # force regularisation: magnitude + rate between consecutive frames of the same point (and, rate_ends, the step
    # from and to zero at a point's first and last frame in contact)
    Hf = eps_f * sp.identity(3 * nf, format="csc")
    tp, pp = np.nonzero((fidx[1:] >= 0) & (fidx[:-1] >= 0))  # the same point in contact at frames t and t + 1
    if len(tp):
        a_, b_ = fidx[tp, pp], fidx[tp + 1, pp]
        npair = len(tp)
        Dr = sp.csr_matrix((np.r_[-np.ones(3 * npair), np.ones(3 * npair)],
                            (np.r_[np.arange(3 * npair), np.arange(3 * npair)],
                             np.r_[(3 * a_[:, None] + np.arange(3)).ravel(), (3 * b_[:, None] + np.arange(3)).ravel()])),
                           shape=(3 * npair, 3 * nf))
        Hf = Hf + eps_r * (Dr.T @ Dr)
    if S.rate_ends:
        # A point's first and last frame in contact: its force's step from (to) the zero it has off contact, as the
        # split penalises it (its rate term runs over every point and frame, zero where a point is not in contact).
        on = fidx >= 0
        ends = np.r_[fidx[1:][on[1:] & ~on[:-1]], fidx[:-1][on[:-1] & ~on[1:]]]  # (the trial's own ends: no step)
        if len(ends):
            cnt = np.bincount(ends, minlength=nf).astype(float)
            Hf = Hf + eps_r * sp.diags(np.repeat(cnt, 3))
    sd = _parameter_prior_sd(S, len(par.dyn.segments))[:n_theta]
    Hth = sp.diags(1.0 / sd**2) if n_theta else sp.csc_matrix((0, 0))
    gth = theta[:n_theta] / sd**2 if n_theta else np.zeros(0)
    Hr = sp.identity(n_r) / S.eom_sd_bw**2 if S.eom_weight is None else S.eom_weight
    Hmat = sp.block_diag([Hq, sp.csc_matrix((n_c * nq, n_c * nq)), Hf, Hth, Hr], format="csc")  # dc: no own cost
    gvec = np.r_[gq, np.zeros(n_c * nq), np.zeros(3 * nf), gth, np.zeros(n_r)]
    return Hmat, gvec


def _eom_constraints(pb: _Problem, lin: _Linearisation, lay: _Layout, active, f_pts, W_pl, n_theta, floor_z=None):
    """EOM at interior frames, in units of BW (force) and BW·m (moment): the sparse rows (6·(T−2), N) and their rhs.

    Row block ``t``: ``∂W/∂q`` (plus the bilinear contact term ``[f^k]× J δq`` of the points in contact) on ``dq_t``;
    ``∂W/∂q̇·B1[t,k] + ∂W/∂q̈·B2[t,k]`` on each spline coefficient ``k`` of frame ``t`` (``q̇``, ``q̈`` are the
    spline's); ``−[p×; I]`` on each point force of the frame; ``∂W/∂θ``; and the residual ``r`` (identity)."""
    spl, nq, BW, fidx, T = pb.spl, pb.nq, pb.BW, lay.fidx, pb.T
    A, B, C = lin.jac
    ti = pb.interior
    row0 = 6 * np.arange(len(ti))  # first row of each interior frame
    r_, c_, v_ = [], [], []

    def add(rows, cols, vals):
        keep = vals != 0.0
        r_.append(rows[keep])
        c_.append(cols[keep])
        v_.append(vals[keep])

    ii6, jq = np.arange(6)[:, None], np.arange(nq)[None, :]
    # coordinates of frame t: ∂W/∂q and the bilinear contact term (points in contact with a force)
    fa = np.where(active[ti][..., None], f_pts[ti], 0.0)
    Aq = A[ti].copy()
    Jc, pc = lin.Jc[ti], lin.pc
    if floor_z is not None:  # forces at the floor under the sole points: the application point moves horizontally only
        Jc = Jc.copy()
        Jc[:, :, 2] = 0.0
        pc = pc.copy()
        pc[..., 2] = floor_z
    Aq[:, :3] += np.einsum("tpij,tpjk->tik", skew(fa), Jc)
    add((row0[:, None, None] + ii6).repeat(nq, 2).ravel(), np.broadcast_to(ti[:, None, None] * nq + jq, Aq.shape).ravel(), Aq.ravel() / BW)
    # spline coefficients of frame t
    B1, B2 = spl.B1.tocsr(), spl.B2.tocsr()
    pairs = (B1[ti] != 0).maximum(B2[ti] != 0).tocoo()
    tt, kk = pairs.row, pairs.col  # tt indexes ti
    b1 = np.asarray(B1[ti[tt], kk]).ravel()
    b2 = np.asarray(B2[ti[tt], kk]).ravel()
    Bk = B[ti[tt]] * b1[:, None, None] + C[ti[tt]] * b2[:, None, None]  # (pairs, 6, nq)
    add((row0[tt][:, None, None] + ii6).repeat(nq, 2).ravel(), np.broadcast_to(lay.off_c + kk[:, None, None] * nq + jq, Bk.shape).ravel(),
        Bk.ravel() / BW)
    # point forces of frame t: −[p×; I] f (f in BW)
    tp, pp = np.nonzero(fidx[ti] >= 0)
    if len(tp):
        Mblk = np.concatenate([-skew(pc[ti[tp], pp]), -np.broadcast_to(np.eye(3), (len(tp), 3, 3))], axis=1)  # (n, 6, 3)
        add((row0[tp][:, None, None] + ii6).repeat(3, 2).ravel(),
            np.broadcast_to(lay.off_f + 3 * fidx[ti[tp], pp][:, None, None] + np.arange(3)[None, None, :], Mblk.shape).ravel(), Mblk.ravel())
    if n_theta:
        Wt = lin.Wth[ti][:, :, :n_theta] / BW
        add((row0[:, None, None] + ii6).repeat(n_theta, 2).ravel(), np.broadcast_to(lay.off_th + np.arange(n_theta), Wt.shape).ravel(), Wt.ravel())
    n_rows = 6 * len(ti)
    r_.append(np.arange(n_rows))
    c_.append(lay.off_r + np.arange(n_rows))
    v_.append(np.ones(n_rows))  # the residual the solve leaves, r (in BW), penalised with sd eom_sd_bw
    Aeom = sp.csr_matrix((np.concatenate(v_), (np.concatenate(r_), np.concatenate(c_))), shape=(n_rows, lay.N))
    # W + ... − p^k×f − f − W_pl = 0  (bilinear term: + [f^k]× J δq already in the q block)
    rhs = ((W_pl[ti] - lin.W[ti]) / BW).reshape(-1)
    return Aeom, rhs


def _contact_rows(con: _Contacts, active, S: _Settings, dt: float):
    """The contact penalties' point-frames and standard deviations, for the QP (:func:`_contact_penalties`) and the
    true objective (:class:`_Merit`) alike: ``t_h, p_h`` the point-frames on the floor at rest height, ``t_s, p_s``
    those not sliding since the frame before (both frames in contact), ``s_h`` (m) and ``s_s`` (m per frame) their
    sds -- the stated tolerances, at least what the input kinematics show there when ``S.soften``."""
    t_h, p_h = np.nonzero(active)  # on the floor at rest height
    t_s, p_s = np.nonzero(active[1:] & active[:-1])  # not sliding between consecutive contact frames
    t_s = t_s + 1
    s_h = np.full(len(t_h), S.floor_tolerance_m)
    s_s = np.full(len(t_s), S.slide_speed_mps * dt)
    if S.soften:
        s_h = np.maximum(s_h, np.abs(con.pc_in[t_h, p_h, 2] - con.floor - con.rest[p_h]))
        s_s = np.maximum(s_s, np.linalg.norm(con.pc_in[t_s, p_s, :2] - con.pc_in[t_s - 1, p_s, :2] - con.v_g[:2] * dt, axis=1))
    return t_h, p_h, t_s, p_s, s_h, s_s


def _contact_penalties(pb: _Problem, lin: _Linearisation, lay: _Layout, con: _Contacts, active, S: _Settings, Hmat, gvec):
    """Contact kinematics: on the floor at rest height and not sliding, as penalties with the stated tolerances as
    standard deviations (hard constraints would make a QP infeasible whenever the rest heights of a foot's points are
    not those of one rigid flat foot).  Returns the cost with them and their misfit at the current point."""
    T, nq, dt, pc, Jc = pb.T, pb.nq, pb.dt, lin.pc, lin.Jc
    jq = np.arange(nq)
    t_h, p_h, t_s, p_s, s_h, ss = _contact_rows(con, active, S, dt)
    n_h, n_s = len(t_h), 2 * len(t_s)
    if not n_h + n_s:
        return Hmat, gvec, 0.0
    rows = [np.repeat(np.arange(n_h), nq)]
    cols = [(t_h[:, None] * nq + jq).ravel()]
    vals = [Jc[t_h, p_h, 2].ravel()]
    d = [con.floor + con.rest[p_h] - pc[t_h, p_h, 2]]
    s = [s_h]
    if n_s:
        rs = n_h + np.arange(n_s).reshape(-1, 2)  # (n, 2): x and y rows of each pair
        for k in range(2):
            rows.append(np.repeat(rs[:, k], 2 * nq))
            cols.append(np.concatenate([t_s[:, None] * nq + jq, (t_s[:, None] - 1) * nq + jq], axis=1).ravel())
            vals.append(np.concatenate([Jc[t_s, p_s, k], -Jc[t_s - 1, p_s, k]], axis=1).ravel())
        dd = con.v_g[:2] * dt - (pc[t_s, p_s, :2] - pc[t_s - 1, p_s, :2])  # (n, 2)
        order = np.argsort(rs.ravel())
        d.append(dd.ravel()[order])
        s.append(np.repeat(ss, 2))
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_h + n_s, lay.N))
    d, s = np.concatenate(d), np.concatenate(s)
    iw = 1.0 / s**2
    Hmat = (Hmat + K.T @ sp.diags(iw) @ K).tocsc()
    gvec = gvec - K.T @ (iw * d)
    return Hmat, gvec, float(np.sum(iw * d**2))


def _solve_active_set(pb: _Problem, lay: _Layout, Hmat, gvec, Aeom, rhs, free, facet_set, theta, q, par: _BodyParameters,
                      S: _Settings, measured, it, f0=None, reuse: "_Reuse | None" = None):
    """The QP, reduced to the free spline coefficients, forces and parameters, solved to its minimum (module docstring,
    "Method, and why"): the previous QP's held set first, then (unless that settled) the interior point
    (:func:`_interior_point`) and the crossover to the held set it identifies.  A held set is solved as equalities by one
    banded Cholesky factorisation (held pyramid facets met by construction) and a Schur complement on it for the held
    bounds.  ``facet_set`` (the pyramid facets held, kept between iterations while the contacts do not change) is
    updated in place; ``f0`` (nf, 3) the current point forces in BW, the incumbent's start.  Returns the step x (N,),
    the number of held-set solves, the parameters' covariance, whether the QP settled (its answer certified the minimum:
    exactly by feasibility and the multipliers' signs, or within the interior point's duality gap) and the interior
    point's iterations (0 when it was not needed).  ``reuse`` (a solve's :class:`_Reuse`): a QP on the matrices of the
    last one it recorded takes their reduced Hessian and first factorisation from it, and without point forces the
    banded layout of the last factorisation (the same numbers, computed once).

    The reduction is exact: the coordinates' step is the spline's, ``dq = B0 dc``; the natural end conditions and the
    held coordinates are met by construction (``dc = N z`` for the free coordinates, :attr:`SplineDerivatives.N`;
    ``dc = 0`` for the held ones); the EOM residual ``r = rhs − A_eom x`` is substituted into its penalty.  What is
    left, ``u = [z, f, θ]``, has a positive definite Hessian (markers and smoothing on every free coordinate, force
    regularisation, priors), banded along the knots but for the few parameters."""
    T, nq, spl, n_theta = pb.T, pb.nq, pb.spl, par.n_theta
    nf, nx, off_f, off_th, off_r, N = lay.nf, lay.nx, lay.off_f, lay.off_th, lay.off_r, lay.N
    qf = q.reshape(-1)
    lo_all, hi_all = np.tile(pb.prob.lower, T), np.tile(pb.prob.upper, T)
    fr = _facet_normals(S.mu, S.facet_heading)
    bases = _facet_null_spaces(fr)  # per subset of held facets: the same for every factorisation of this QP
    th_bound = np.r_[S.mass_bound, S.com_bound_m, S.com_bound_m, S.com_bound_m, np.full(len(par.dyn.segments), S.segment_bound)][:n_theta]
    fidx = np.flatnonzero(free)
    nfree = len(fidx)
    Sel = sp.csr_matrix((np.ones(nfree), (fidx, np.arange(nfree))), shape=(nq, nfree))
    n_rest = 3 * nf + n_theta
    Nx = off_r  # x without the residual r
    Ae = Aeom[:, :Nx]
    # The reduced Hessian depends on Hmat, Aeom and the free coordinates only: a QP on the same matrices (the
    # second-order correction's, beside its iteration's) takes it, and its first held set's factorisation, from the
    # last QP recorded in ``reuse``.
    dims = (T, nq, nf, n_theta, off_r, n_rest)
    last = reuse.qp if reuse is not None else None
    if last is not None and last[0] is Hmat and last[1] is Aeom and np.array_equal(last[2], free) and last[3] == dims:
        Zu, AeZ, Hu, W_r, Zq = last[4]
        factors = last[5]  # frozenset of held facets -> (R, F, ZR), for the first held set
    else:
        if reuse is not None:
            reuse.qp = None  # the last QP's matrices are freed before this one's are made (peak memory)
        Zu = sp.block_diag([sp.vstack([sp.kron(spl.B0 @ spl.N, Sel), sp.kron(spl.N, Sel)]), sp.identity(n_rest)], format="csr")
        if abs(Aeom[:, off_r:] - sp.identity(lay.n_r)).max() > 0 or Hmat[:Nx, off_r:].nnz:
            raise AssertionError("the EOM residual enters the QP other than as r = rhs - A x with its own penalty")
        W_r = Hmat[off_r:, off_r:].tocsr()  # the residual's weight: diagonal, or 6x6 blocks per frame (no plates)
        AeZ = (Ae @ Zu).tocsr()
        Hu = (Zu.T @ Hmat[:Nx, :Nx] @ Zu + AeZ.T @ W_r @ AeZ).tocsr()
        Zq = Zu[:nx].tocsr()  # the coordinates' step from u
        factors = {}
        if reuse is not None:
            reuse.qp = (Hmat, Aeom, np.array(free, copy=True), dims, (Zu, AeZ, Hu, W_r, Zq), factors)
    gu = Zu.T @ gvec[:Nx] - AeZ.T @ (W_r @ rhs)
    # band order: the spline coefficients' slot, the forces at their frame's slot (+2: q_t's coefficients are t..t+5)
    slot_z = np.repeat(np.arange(T), nfree).astype(float)
    slot_point = np.nonzero(lay.fidx >= 0)[0] + 2.5 if nf else np.zeros(0)
    n_z = T * nfree
    nu = Hu.shape[0]
    n_as = 0
    sl_f = slice(n_z, n_z + 3 * nf)

    def qval(uu):
        return 0.5 * uu @ (Hu @ uu) + gu @ uu

    def project(uu):  # the forces into their pyramids
        if nf:
            uu[sl_f] = _project_pyramid(uu[sl_f].reshape(nf, 3), S.mu, S.facet_heading).reshape(-1)
        return uu

    # bounded variables (coordinates' and parameters' steps, x index bidx): lo_x <= step <= hi_x
    lo_x = np.r_[lo_all - qf, -th_bound - theta[:n_theta]]
    hi_x = np.r_[hi_all - qf, th_bound - theta[:n_theta]]
    bidx = np.r_[np.arange(nx), off_th + np.arange(n_theta)].astype(int)
    bpos = {int(k): i for i, k in enumerate(bidx)}

    def xb_of(uu):
        return np.r_[Zq @ uu, uu[n_z + 3 * nf:]] if n_theta else Zq @ uu

    # The incumbent: the best feasible point found so far, from the current point (zero step, current forces).
    u_best = np.zeros(nu)
    if nf and f0 is not None:
        u_best[sl_f] = np.asarray(f0, float).reshape(-1)
        project(u_best)
    q_best = qval(u_best)
    bound_set = {}
    held = None
    settled = False
    seen = set()
    ipm = None  # once the interior point ran: (converged, iterations)
    n_cross = 0  # active-set rounds from the interior point's held set
    while n_as < MAX_ACTIVE_SET_SOLVES:
        if held != facet_set:
            # Held pyramid facets are met by construction: each point's force on the null space of its held facets
            # (f = R_v w_v; all four facets held: f = 0), which keeps the system banded; a new factorisation.
            held = set(facet_set)
            if frozenset(held) in factors:
                R, F, ZR = factors[frozenset(held)]
            else:
                Rf, slot_w = _facet_basis(held, bases, nf, slot_point)
                R = sp.block_diag([sp.identity(n_z), Rf, sp.identity(n_theta)], format="csr")
                # without point forces R is the identity: the products would copy Hu, Zu and gu (exactly)
                Hr = Hu if not nf else (R.T @ Hu @ R).tocsr()
                order = np.argsort(np.r_[slot_z, slot_w], kind="stable")
                try:
                    # without point forces every QP of the solve has one pattern: its layout is kept for the next
                    F = _BandedFactor(Hr, order, np.arange(n_z + len(slot_w), Hr.shape[0]), reuse=reuse if not nf else None)
                except np.linalg.LinAlgError:
                    raise SolveError(f"{pb.src}: the consistent reconstruction's equations are singular at iteration {it + 1}: "
                                     + _infeasibility_hint(measured, S.known_loads)) from None
                ZR = Zu if not nf else (Zu @ R).tocsr()
                if not factors:  # the QP's first held set (a QP on the same matrices starts from it): one factor kept
                    factors[frozenset(held)] = (R, F, ZR)
            w0 = -F.solve(gu if not nf else R.T @ gu)
        C, d = _active_rows(bound_set, set(), fr, nf, off_f, Nx)
        lam = None
        if C is None:
            w = w0
        else:  # held bounds: a Schur complement on the same factorisation
            Cu = (C @ ZR).tocsr()
            W = F.solve(Cu.T.toarray())
            try:
                lam = np.linalg.solve(Cu @ W + 1e-12 * np.eye(len(d)), Cu @ w0 - d)
            except np.linalg.LinAlgError:
                raise SolveError(f"{pb.src}: the consistent reconstruction's active constraints are dependent at iteration {it + 1}: "
                                 + _infeasibility_hint(measured, S.known_loads)) from None
            w = w0 - W @ lam
        u = R @ w
        if not np.all(np.isfinite(u)) or (C is not None and np.linalg.norm(Cu @ w - d, np.inf) > 1e-6 * max(1.0, np.linalg.norm(d, np.inf))):
            raise SolveError(f"{pb.src}: the consistent reconstruction's QP has no solution at iteration {it + 1}: " + _infeasibility_hint(measured, S.known_loads))
        n_as += 1
        seen.add((frozenset(facet_set), frozenset(bound_set)))
        # violated constraints at the held set's minimiser u, with their violation
        adds = []
        if nf:
            viol = u[sl_f].reshape(nf, 3) @ fr.T
            for v, k in zip(*np.nonzero(viol > 1e-9)):
                if (v, k) not in facet_set:
                    adds.append((float(viol[v, k]), ("f", (int(v), int(k)))))
        xb = xb_of(u)
        over = np.maximum(lo_x - xb, xb - hi_x)
        for i in np.flatnonzero(over > 1e-9):
            if int(bidx[i]) not in bound_set:
                adds.append((float(over[i]), ("b", int(bidx[i]), float(np.clip(xb[i], lo_x[i], hi_x[i])))))
        # The incumbent improves along the segment to u with its forces projected into their pyramids, when u meets
        # every bound (both ends feasible, so is the segment; the cost on it is an exact parabola, minimised).
        if not any(c[1][0] == "b" for c in adds):
            dlt = project(u.copy()) - u_best
            Hd = Hu @ dlt
            curv, slope = float(dlt @ Hd), float((Hu @ u_best + gu) @ dlt)
            if slope < 0.0:
                t = min(1.0, -slope / curv) if curv > 0 else 1.0
                qc = q_best + t * slope + 0.5 * t * t * curv
                if qc < q_best:
                    u_best, q_best = u_best + t * dlt, qc
        if ipm is not None:
            n_cross += 1
        changes = adds
        if not adds:  # u is feasible: the multipliers of the held facets and bounds
            drop = set()
            grad = Hu @ u + gu
            if nf and facet_set:
                drop = _facets_to_drop(facet_set, set(), fr, grad[sl_f].reshape(nf, 3))
            changes = []
            if drop:  # ordered by the point's gradient on the facet's normal (how far the multiplier is off)
                g3 = grad[sl_f].reshape(nf, 3)
                changes = [(float(g3[v] @ fr[k]), ("-f", (v, k))) for v, k in drop]
            if lam is not None:  # ∇q + Cᵀλ = 0 for the held bounds: λ ≥ 0 at an upper bound, ≤ 0 at a lower one
                tol = 1e-9 * max(1.0, float(np.max(np.abs(lam))))
                for k, l in zip(sorted(bound_set), lam):
                    i = bpos[k]
                    upper = abs(bound_set[k] - hi_x[i]) <= abs(bound_set[k] - lo_x[i])
                    if (upper and l < -tol) or (not upper and l > tol):
                        changes.append((abs(float(l)), ("-b", k)))
            if not changes:
                settled = True  # KKT: u is feasible, the minimiser on its held set, and every multiplier has its sign
                u_best = u
                break
        if ipm is not None and n_cross >= IPM_CROSSOVER_ROUNDS:
            break  # the interior point's answer (the incumbent) stands
        # The held set is not the minimum's.  After the first round (the warm start) the QP is solved by the interior
        # point from the incumbent, and the rounds go on from the held set it identifies (its crossover to the exact
        # minimiser), each changing the held set by every violated constraint or else every wrong-signed multiplier
        # (primal-dual active set); a repeated held set ends them with the interior point's answer.
        fs, bs = _changed_sets(facet_set, bound_set, changes)
        if ipm is not None and (frozenset(fs), frozenset(bs)) in seen:
            break
        if ipm is None:
            Cin, din, ib, up = _qp_inequalities(nu, n_z, nf, n_theta, Zq, lo_x, hi_x, S.mu, S.facet_heading)
            order_u = np.argsort(np.r_[slot_z, np.repeat(slot_point, 3)], kind="stable")
            u_ip, lam_ip, s_ip, conv, k_ip = _interior_point(Hu, gu, Cin, din, order_u, np.arange(n_z + 3 * nf, nu), u_best,
                                                             IPM_GAP * STATIONARITY)
            ipm = (conv, k_ip)
            u_ip = project(u_ip)
            q_ip = qval(u_ip)
            if q_ip <= q_best:
                u_best, q_best = u_ip, q_ip
            act = lam_ip > s_ip  # its held set: the constraints whose multiplier exceeds their slack
            fs = {(int(v), int(k)) for v, k in zip(*np.divmod(np.flatnonzero(act[:4 * nf]), 4))}
            bs = {int(bidx[i]): float(hi_x[i] if u_ else lo_x[i]) for i, u_ in zip(ib[act[4 * nf:]], up[act[4 * nf:]])}
        facet_set.clear()
        facet_set |= fs
        bound_set = bs
    if not settled and ipm is not None and ipm[0]:
        settled = True  # the interior point's duality gap certifies its answer within IPM_GAP·STATIONARITY of the minimum
    u = u_best
    xr = Zu @ u
    x = np.r_[xr, rhs - Ae @ xr]
    # The parameters' marginal covariance under the last QP's Gauss-Newton Hessian (its cost is half the negative log
    # posterior: marker sd, EOM residual sd and priors as stated): the inverse of the Schur complement.
    theta_cov = np.linalg.inv(F.Lt @ F.Lt.T) if n_theta else None
    # Settled: a held set's KKT check passed (its minimiser feasible, every multiplier of its sign), or the interior
    # point converged.  Otherwise the QP's answer is a feasible point, not necessarily its minimum.
    return x, n_as, theta_cov, settled, (ipm[1] if ipm is not None else 0)


def _changed_sets(facet_set, bound_set, changes):
    """The held facets and bounds after ``changes`` (``(size, (kind, key[, value]))``: ``"f"``/``"-f"`` adds/drops a
    facet, ``"b"``/``"-b"`` holds a bound at a value / releases it), as new objects."""
    fs, bs = set(facet_set), dict(bound_set)
    for _, c in changes:
        if c[0] == "f":
            fs.add(c[1])
        elif c[0] == "b":
            bs[c[1]] = c[2]
        elif c[0] == "-f":
            fs.discard(c[1])
        else:
            bs.pop(c[1], None)
    return fs, bs


def _facets_to_drop(facet_set, dropped, fr, grad_f):
    """Held pyramid facets whose multiplier is negative at the QP's solution: ``grad_f`` (nf, 3) the reduced cost's
    gradient on each point force (BW).  KKT for ``min ½uᵀHu + gᵀu`` s.t. ``a_kᵀ f ≤ 0``: ``∇_f + Σ λ_k a_k = 0``,
    ``λ ≥ 0``.  Per point, λ by least squares on its held facets (non-negative least squares when they are dependent,
    all four at f = 0; then the facets that carry no multiplier are dropped if the gradient is not in their cone).
    ``dropped`` (facets dropped before in this QP) is kept for the record."""
    from scipy.optimize import nnls

    nf = len(grad_f)
    mask = _held_masks(facet_set, nf)
    tol = 1e-6 * max(1e-6, float(np.max(np.abs(grad_f)))) if nf else 0.0
    drop = set()
    for m in np.unique(mask[mask > 0]):
        ks = [k for k in range(len(fr)) if m >> k & 1]
        A = fr[ks].T  # (3, n_k): columns the facet normals
        v = np.flatnonzero(mask == m)
        B = -grad_f[v]  # (n_v, 3)
        if np.linalg.matrix_rank(A) == len(ks):  # independent facets: the least-squares multipliers, all points at once
            lam = B @ np.linalg.pinv(A).T  # (n_v, n_k)
            for i, j in zip(*np.nonzero(lam < -tol)):
                drop.add((int(v[i]), ks[j]))
        else:
            for i, b in zip(v, B):
                lam, res = nnls(A, b)
                if res > tol:
                    drop |= {(int(i), k) for k, l in zip(ks, lam) if l <= tol}
    return drop


#: Largest number of equality-constrained solves of one QP's active set (friction facets, bounds): the warm start
#: and the crossover's rounds stay below it; then the QP's incumbent (its best feasible point) is its answer.
MAX_ACTIVE_SET_SOLVES = 100
#: Active-set rounds from the interior point's held set (its crossover to an exactly solved held set).
IPM_CROSSOVER_ROUNDS = 3
#: The interior point's duality gap at convergence, as a fraction of :data:`STATIONARITY`.
IPM_GAP = 1e-3


def _facet_normals(mu, heading=0.0):
    """The outward normals (4, 3) of the friction pyramid ``|f_u|, |f_v| ≤ μ f_z``, ``u`` the horizontal direction at
    ``heading`` (rad about the vertical from world x; the walking direction, as the split's pyramid) and ``v`` across it:
    a force is inside it when ``fr @ f ≤ 0`` (facet ``k`` of point ``v`` is the pair ``(v, k)`` of the held sets)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, s, -mu], [-c, -s, -mu], [-s, c, -mu], [s, -c, -mu]], float)


def _project_pyramid(F, mu, heading=0.0):
    """Euclidean projection of forces ``F`` (n, 3) onto the friction pyramid of :func:`_facet_normals`: in the
    pyramid's own axes (a rotation about the vertical, which keeps distances), the nearest feasible point among the
    projections onto each face's affine hull (the point itself, the four facets, the four edge rays, the apex), which
    is the projection (the true one lies in the relative interior of one face)."""
    F = np.asarray(F, float)
    if not len(F):
        return F.copy()
    c, s = np.cos(heading), np.sin(heading)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # pyramid axes -> world
    F = F @ R  # in the pyramid's axes
    fr = _facet_normals(mu)
    cands = [F]
    for a in fr:
        cands.append(F - np.outer(F @ a / (a @ a), a))
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            e = np.array([sx * mu, sy * mu, 1.0])
            e /= np.linalg.norm(e)
            cands.append(np.outer(np.maximum(F @ e, 0.0), e))
    cands.append(np.zeros_like(F))
    Cd = np.stack(cands, axis=1)  # (n, 10, 3)
    scale = 1e-12 * max(1.0, float(np.max(np.abs(F))))
    feas = np.all(Cd @ fr.T <= scale, axis=2)
    dist = np.where(feas, np.sum((Cd - F[:, None]) ** 2, axis=2), np.inf)
    return Cd[np.arange(len(F)), np.argmin(dist, axis=1)] @ R.T


def _facet_null_spaces(fr):
    """For every subset of the pyramid's facets (bit ``k`` of the index: facet ``k`` held), an orthonormal basis
    (3, 3 − rank) of the held facets' null space (the identity for none held)."""
    out = []
    for mask in range(1 << len(fr)):
        ks = [k for k in range(len(fr)) if mask >> k & 1]
        if not ks:
            out.append(np.eye(3))
            continue
        _, sv, Vt = np.linalg.svd(fr[ks])
        rank = int(np.sum(sv > 1e-12 * sv[0]))
        out.append(Vt[rank:].T)
    return out


def _held_masks(held, nf):
    """(nf,) int: per force variable, the bit mask of its held pyramid facets."""
    mask = np.zeros(nf, np.int64)
    if held:
        vk = np.array([(v, k) for v, k in held if v < nf], int).reshape(-1, 2)
        np.bitwise_or.at(mask, vk[:, 0], 1 << vk[:, 1])
    return mask


def _facet_basis(held, bases, nf, slot_point):
    """Force variables with their held pyramid facets met by construction: ``f = R w``, R (3·nf, n_w) block diagonal
    (identity for a point without held facets, an orthonormal basis of the held facets' null space otherwise), and
    each column's band slot (its point's).  Points are grouped by their set of held facets (at most 16); ``bases`` is
    :func:`_facet_null_spaces` of the pyramid, computed once per QP."""
    mask = _held_masks(held, nf)
    nb = np.array([b.shape[1] for b in bases])[mask]  # columns per point
    col0 = np.r_[0, np.cumsum(nb)[:-1]]
    ncol = int(nb.sum())
    if not ncol:
        return sp.csr_matrix((3 * nf, 0)), np.zeros(0)
    rows, cols, vals = [], [], []
    for m in np.unique(mask):
        B = bases[m]
        if not B.shape[1]:
            continue
        v = np.flatnonzero(mask == m)
        r, c = np.nonzero(np.ones_like(B, bool))
        rows.append((3 * v[:, None] + r).ravel())
        cols.append((col0[v][:, None] + c).ravel())
        vals.append(np.broadcast_to(B[r, c], (len(v), len(r))).ravel())
    Rf = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * nf, ncol))
    return Rf, np.repeat(slot_point, nb)


def _active_rows(bound_set, facet_set, fr, nf, off_f, N):
    """The active inequalities as equalities ``C x = d`` on the QP's variables (without the EOM residual): bounds
    (``bound_set``: variable -> value) and friction-pyramid facets (``facet_set``); (None, None) when none is active."""
    Ar, br = [], []
    if bound_set:
        ks = np.array(sorted(bound_set))
        Ar.append(sp.csr_matrix((np.ones(len(ks)), (np.arange(len(ks)), ks)), shape=(len(ks), N)))
        br.append(np.array([bound_set[k] for k in ks]))
    fkeys = sorted((v, k) for v, k in facet_set if v < nf)
    if fkeys:
        rr = np.repeat(np.arange(len(fkeys)), 3)
        cc = np.concatenate([off_f + 3 * v + np.arange(3) for v, _ in fkeys])
        vv = np.concatenate([fr[k] for _, k in fkeys])
        Ar.append(sp.csr_matrix((vv, (rr, cc)), shape=(len(fkeys), N)))
        br.append(np.zeros(len(fkeys)))
    if not Ar:
        return None, None
    return sp.vstack(Ar, format="csr"), np.concatenate(br)


def _concat(parts, dtype):
    """``np.concatenate(parts)``, or an empty array of ``dtype`` when there are none."""
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


def _qp_inequalities(nu, n_z, nf, n_theta, Zq, lo_x, hi_x, mu, heading=0.0):
    """The QP's inequalities on ``u = [z, f, θ]`` as rows ``C u ≤ d``: the four friction-pyramid facets of every point
    force (``a_kᵀ f ≤ 0``, rows ``4v + k``), then the finite bounds of the bounded vector ``[Zq u, θ]`` (the
    coordinates' and parameters' steps; rows of held coordinates, which do not move, are left out).  Returns ``C``
    (sparse), ``d``, each bound row's index ``i`` in the bounded vector and whether it is an upper bound."""
    fr = _facet_normals(mu, heading)
    blocks, d, idx, upper = [], [], [], []
    if nf:
        v, k = np.divmod(np.arange(4 * nf), 4)
        rows = np.repeat(np.arange(4 * nf), 3)
        cols = n_z + 3 * np.repeat(v, 3) + np.tile(np.arange(3), 4 * nf)
        vals = fr[k].ravel()
        keep = vals != 0
        blocks.append(sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(4 * nf, nu)))
        d.append(np.zeros(4 * nf))
    Xb = sp.vstack([Zq, sp.csr_matrix((np.ones(n_theta), (np.arange(n_theta), n_z + 3 * nf + np.arange(n_theta))),
                                      shape=(n_theta, nu))], format="csr")
    moves = np.diff(Xb.indptr) > 0
    for sign, bnd, up in ((1.0, hi_x, True), (-1.0, lo_x, False)):
        i = np.flatnonzero(moves & np.isfinite(bnd))
        if len(i):
            blocks.append(sign * Xb[i])
            d.append(sign * bnd[i])
            idx.append(i)
            upper.append(np.full(len(i), up))
    C = sp.vstack(blocks, format="csr") if blocks else sp.csr_matrix((0, nu))
    return C, _concat(d, float), _concat(idx, int), _concat(upper, bool)


def _interior_point(H, g, C, d, order, border, u0, gap_tol, max_iter=None):
    """``min ½uᵀHu + gᵀu`` subject to ``Cu ≤ d`` by Mehrotra's predictor-corrector primal-dual interior-point method
    (Nocedal & Wright 2006, sec. 16.6, one step length for the primal and dual variables, as a QP needs).  Every
    iteration factorises the normal equations' matrix ``H + Cᵀ diag(λ/s) C`` once (:class:`_BandedFactor`: ``order``
    and ``border`` as there; the band is that of ``H`` and the rows' outer products, which here keep ``H``'s: a facet
    touches one point's force, a bound the spline coefficients of one frame) and solves it twice, for the affine predictor and the centred corrector.  The start is ``u0`` with every
    slack at least :data:`IPM_SLACK0` past its constraint and every multiplier :data:`IPM_MULTIPLIER0` times the
    largest gradient at ``u0``; it need not be feasible.

    Returns ``(u, λ, s, converged, iterations)``.  Converged: the duality gap ``sᵀλ`` is at most ``gap_tol`` and the
    primal and dual residuals are at rounding level (:data:`IPM_FEASIBILITY`, relative to ``d`` and ``g``); for a
    convex QP the gap then bounds the cost of ``u`` above the minimum."""
    max_iter = IPM_MAX_ITERATIONS if max_iter is None else max_iter
    C = sp.csr_matrix(C)
    m, n = C.shape
    if not m:  # no inequality: the unconstrained minimiser
        return _BandedFactor(H, order, border).solve(-g), np.zeros(0), np.zeros(0), True, 0
    Ct = C.T.tocsr()
    Hc = sp.coo_matrix(H)
    # The normal matrix's entries: H's, then each row r of C's outer product c_r c_rᵀ (weighted by λ_r/s_r).
    Cc = C.tocoo()
    rr = np.argsort(Cc.row, kind="stable")
    r_of, c_of, v_of = Cc.row[rr], Cc.col[rr], Cc.data[rr]
    starts = np.r_[0, np.cumsum(np.bincount(r_of, minlength=m))]
    pr_row, pr_i, pr_j, pr_v = [], [], [], []
    for nnz in np.unique(np.diff(starts)):  # rows grouped by their number of entries: all pairs at once
        if not nnz:
            continue
        rows = np.flatnonzero(np.diff(starts) == nnz)
        ent = starts[rows][:, None] + np.arange(nnz)  # (n_rows, nnz)
        a, b = np.meshgrid(np.arange(nnz), np.arange(nnz), indexing="ij")
        pr_row.append(np.repeat(rows, nnz * nnz))
        pr_i.append(c_of[ent[:, a.ravel()]].ravel())
        pr_j.append(c_of[ent[:, b.ravel()]].ravel())
        pr_v.append((v_of[ent[:, a.ravel()]] * v_of[ent[:, b.ravel()]]).ravel())
    pr_row, pr_i, pr_j, pr_v = _concat(pr_row, int), _concat(pr_i, int), _concat(pr_j, int), _concat(pr_v, float)
    lay = _BandLayout(order, border, np.r_[Hc.row, pr_i], np.r_[Hc.col, pr_j], n)
    nH = Hc.nnz
    u = np.asarray(u0, float).copy()
    s = np.maximum(d - C @ u, 0.0) + IPM_SLACK0
    lam = np.full(m, max(IPM_MULTIPLIER0 * float(np.linalg.norm(H @ u + g, np.inf)), 1e-12))
    scale_p = 1.0 + (float(np.linalg.norm(d, np.inf)) if m else 0.0)
    scale_d = 1.0 + float(np.linalg.norm(g, np.inf))
    vals = np.r_[Hc.data, np.zeros(len(pr_v))]

    def max_step(v, dv):
        neg = dv < 0
        return min(1.0, float(np.min(-v[neg] / dv[neg]))) if neg.any() else 1.0

    conv, k = False, 0
    while True:
        rd = H @ u + g + Ct @ lam
        rp = C @ u + s - d
        gap = float(s @ lam)
        if (gap <= gap_tol and np.linalg.norm(rp, np.inf) <= IPM_FEASIBILITY * scale_p
                and np.linalg.norm(rd, np.inf) <= IPM_FEASIBILITY * scale_d):
            conv = True
            break
        if k >= max_iter:
            break
        k += 1
        vals[nH:] = pr_v * (lam / s)[pr_row]
        ab, Hbt, Hbb = lay.assemble(vals)
        Fk = None
        for reg in (0.0, 1e-14, 1e-12, 1e-10):  # near the end λ/s spans many decades: rounding may cost the pivots
            try:
                if reg:
                    ab[0] += reg * float(np.max(ab[0]))
                    Hbb[np.diag_indices_from(Hbb)] += reg * float(np.max(ab[0]))
                Fk = _BandedFactor.from_parts(ab, Hbt, Hbb, lay)
                break
            except np.linalg.LinAlgError:
                continue
        if Fk is None:
            break  # the iterate stands (not converged): its active set still starts the crossover

        def direction(rc):  # rc: the complementarity residual s∘λ − target
            du = Fk.solve(-rd + Ct @ ((rc - lam * rp) / s))
            ds = -rp - C @ du
            return du, ds, (-rc - lam * ds) / s

        mu = gap / max(m, 1)
        du, ds, dl = direction(s * lam)  # affine-scaling predictor
        a = min(max_step(s, ds), max_step(lam, dl))
        sigma = (float((s + a * ds) @ (lam + a * dl)) / max(m, 1) / mu) ** 3 if mu > 0 else 0.0
        du, ds, dl = direction(s * lam + ds * dl - sigma * mu)  # corrector, centred
        a = min(1.0, IPM_STEP_FRACTION * min(max_step(s, ds), max_step(lam, dl)))
        u += a * du
        s = np.maximum(s + a * ds, 1e-300)
        lam = np.maximum(lam + a * dl, 1e-300)
    return u, lam, s, conv, k


#: Interior-point iterations per QP (each one banded factorisation); Mehrotra's method needs 10-40 on a convex QP.
IPM_MAX_ITERATIONS = 80
#: Least initial slack of the interior point's inequalities (units of the constraint: BW, rad, m).  The start only
#: changes how many iterations the interior point takes, not the minimum it converges to (on TYPE-3's 11th QP, 15
#: iterations with multipliers starting at 1e-2 of the largest gradient, 22 at 1).
IPM_SLACK0 = 1e-2
#: Initial multipliers of the interior point, as a fraction of the largest gradient of the cost at its start.
IPM_MULTIPLIER0 = 1e-2
#: Relative primal / dual residual of a converged interior point (rounding level of the banded factorisation).
IPM_FEASIBILITY = 1e-9
#: Step fraction to the boundary the interior point takes (keeps the iterates strictly interior).
IPM_STEP_FRACTION = 0.99

class _Reuse:
    """What one solve's QPs hand on (:func:`_iterate` makes one per solve, so concurrent solves share nothing):
    ``layout`` the last banded layout (:meth:`_BandLayout.reused`) and ``qp`` the last QP's matrices and first
    factorisation, for the second-order correction's QP on the same matrices (dropped after every step)."""

    __slots__ = ("layout", "qp")

    def __init__(self):
        self.layout = None
        self.qp = None


class _BandedFactor:
    """Cholesky factor of a sparse symmetric positive definite matrix that is banded in the variable order ``order``
    but for a few ``border`` variables coupled to all (the body parameters): LAPACK's banded Cholesky of the banded
    block and a dense Schur complement for the border.  Raises ``numpy.linalg.LinAlgError`` if not positive definite."""

    def __init__(self, H, order, border, reuse: "_Reuse | None" = None):
        H = sp.csr_matrix(H)
        H.sum_duplicates()  # one entry per position: the band is filled by assignment
        H = H.tocoo()
        lay = _BandLayout.reused(order, border, H.row, H.col, H.shape[0], reuse) if reuse is not None else \
            _BandLayout(order, border, H.row, H.col, H.shape[0])
        self._factor(*lay.assemble(H.data), lay)

    @classmethod
    def from_parts(cls, ab, Hbt, Hbb, lay: "_BandLayout"):
        """The factor of a matrix given in its band layout (:meth:`_BandLayout.assemble`)."""
        self = cls.__new__(cls)
        self._factor(ab, Hbt, Hbb, lay)
        return self

    def _factor(self, ab, Hbt, Hbb, lay):
        from scipy.linalg import cholesky_banded

        self.order, self.border, self.kd = lay.order, lay.border, lay.kd
        self.cb = cholesky_banded(ab, lower=True, check_finite=False)
        if len(self.border):
            self.Hbt = Hbt
            self.Y = self._band_solve(self.Hbt)
            St = Hbb - self.Hbt.T @ self.Y
            self.Lt = np.linalg.cholesky(St)

    def _band_solve(self, b):
        from scipy.linalg import cho_solve_banded

        return cho_solve_banded((self.cb, True), b, check_finite=False)

    def solve(self, b):
        """``H⁻¹ b`` for b (n,) or (n, k)."""
        b = np.asarray(b, float)
        x = np.empty_like(b)
        w = self._band_solve(b[self.order])
        if len(self.border):
            bt = b[self.border] - self.Hbt.T @ w
            xt = np.linalg.solve(self.Lt.T, np.linalg.solve(self.Lt, bt))
            w = w - self.Y @ xt
            x[self.border] = xt
        x[self.order] = w
        return x



class _BandLayout:
    """Where the entries ``(rows, cols)`` of a symmetric matrix go in :class:`_BandedFactor`'s storage: the lower band
    (LAPACK's banded layout, in the variable order ``order``), the band-border block and the border block.
    :meth:`assemble` sums values given per entry (duplicates add) into them."""

    def __init__(self, order, border, rows, cols, n, kd=None):
        self.order, self.border = np.asarray(order, int), np.asarray(border, int)
        pos = np.full(n, -1)
        pos[self.order] = np.arange(len(self.order))
        bpos = np.full(n, -1)
        bpos[self.border] = np.arange(len(self.border))
        pr, pc, br, bc = pos[rows], pos[cols], bpos[rows], bpos[cols]
        low = (pr >= 0) & (pc >= 0) & (pr >= pc)
        self.kd = (int(np.max(pr[low] - pc[low])) if low.any() else 0) if kd is None else kd
        if low.any() and int(np.max(pr[low] - pc[low])) > self.kd:
            raise ValueError("an entry lies outside the band")
        nb, nbd = len(self.order), len(self.border)
        self.shape = (self.kd + 1, nb)
        self.i_low, self.k_low = np.flatnonzero(low), ((pr - pc) * nb + pc)[low]
        ob = (pr >= 0) & (bc >= 0)
        self.i_ob, self.k_ob = np.flatnonzero(ob), (pr * nbd + bc)[ob]
        bb = (br >= 0) & (bc >= 0)
        self.i_bb, self.k_bb = np.flatnonzero(bb), (br * nbd + bc)[bb]

    @classmethod
    def reused(cls, order, border, rows, cols, n, reuse: "_Reuse") -> "_BandLayout":
        """``_BandLayout(order, border, rows, cols, n)``, or the layout ``reuse`` holds when it was made from equal
        arguments: the QPs of a solve without point forces (every load known) have one sparsity pattern, the
        second-order correction's QP beside its iteration's too (with point forces the pattern changes with the
        contacts and held facets, and the factor is not asked to reuse).  Equal arguments give an equal layout, so the
        band is assembled exactly as with a new one; comparing the index arrays costs ~2 ms where building the layout
        costs ~40 ms on a 450-frame trial."""
        args = (np.asarray(order), np.asarray(border), np.asarray(rows), np.asarray(cols))
        last = reuse.layout
        if last is not None and last[0][0] == n and all(a.shape == b.shape for a, b in zip(last[0][1:], args)) \
                and all(np.array_equal(a, b) for a, b in zip(last[0][1:], args)):
            return last[1]
        reuse.layout = None  # the old arrays are freed before the new layout's are made (peak memory)
        lay = cls(*args, n)
        # the arrays are kept, not copied (tens of MB): every caller passes arrays it made for this call and does not
        # change afterwards
        reuse.layout = ((n, *args), lay)
        return lay

    def assemble(self, vals):
        """``(ab, Hbt, Hbb)``: the entries' values ``vals`` summed into the band, band-border and border blocks."""
        nb, nbd = len(self.order), len(self.border)
        ab = np.bincount(self.k_low, vals[self.i_low], minlength=(self.kd + 1) * nb).astype(float).reshape(self.kd + 1, nb)
        Hbt = np.bincount(self.k_ob, vals[self.i_ob], minlength=nb * nbd).astype(float).reshape(nb, nbd)
        Hbb = np.bincount(self.k_bb, vals[self.i_bb], minlength=nbd * nbd).astype(float).reshape(nbd, nbd)
        return ab, Hbt, Hbb

def _results(model, kinematics, measured, pb: _Problem, pl: _PlateLoads, par: _BodyParameters, acc: _AccelerationWeights,
             con: _Contacts, S: _Settings, sol: _Solution, marker_rms0, t_start):
    """The Reconstruction: kinematics on the uniform grid, per-foot loads, inverse dynamics, parameters and info."""
    T, dt, slices, theta, q = pb.T, pb.dt, pb.slices, sol.theta, sol.q
    model_c = par.dyn.model(theta)
    qd, qdd = pb.spl.derivatives(q)
    # The outputs are on the uniform grid the differences assume (files often print rounded times,
    # e.g. 60 Hz as 0.017/0.033 s; a tool differentiating the written file must see the same grid).
    times = pb.times[0] + dt * np.arange(T)
    err, rms, mx, _ = marker_errors(pb.prob, q, pb.targets, pb.w)
    marker_rms1 = float(np.nanmean(rms))
    if marker_rms1 > marker_rms0 + S.max_marker_increase_m:
        if S.known_loads == "split":
            raise SolveError(f"{pb.src}: the split's loads and the markers disagree: following them raises the marker RMS from "
                             f"{1000 * marker_rms0:.1f} to {1000 * marker_rms1:.1f} mm; check the contact detection and the subject "
                             "mass, or reconstruct with no_plate_loads='free'")
        raise SolveError(f"{pb.src}: the measured loads and the markers disagree: following the plates raises the marker RMS from "
                         f"{1000 * marker_rms0:.1f} to {1000 * marker_rms1:.1f} mm; check that plates and markers are synchronised "
                         "(the same time origin and rate) and that the subject mass is right")
    kin_c = Kinematics(times=times, coordinate_names=model.coordinate_names, q=q, qd=qd, qdd=qdd,
                       derivative_method="consistent reconstruction (natural quintic spline through the written q, as OpenSim ID)",
                       marker_names=pb.prob.marker_names, marker_error=err, marker_rms=rms, marker_max=mx, model_name=model.name,
                       info={"cutoff_hz": float(acc.fc), "solver": "consistent"})
    loads = _foot_loads(model, measured, pb, pl, con, sol, times, S.floor_z)
    jl = inverse_dynamics(model_c, kin_c, loads, loads_source="consistent")
    wall = time.perf_counter() - t_start
    params = _parameters_report(model, model_c, par, S, theta, sol.theta_cov)
    info = _info_report(model, kinematics, measured, pb, acc, con, S, sol, marker_rms0, marker_rms1, times, wall)
    _warn_far_from_kinematics(pb.src, info, params, S)
    return Reconstruction(model=model_c, kinematics=kin_c, loads=loads, joint_loads=jl,
                          point_forces=tuple(sol.f_pts[:, sl] for sl in slices), point_active=tuple(sol.active[:, sl] for sl in slices),
                          parameters=params, info=info)


def _foot_loads(model, measured, pb: _Problem, pl: _PlateLoads, con: _Contacts, sol: _Solution, times, floor_z=None) -> ContactLoads:
    """Per-foot loads: the solved point forces' resultant, the plates' loads where a foot stands on one."""
    T, sides, on_plate = pb.T, pb.sides, pl.on_plate
    pc, _ = pb.cprob.fk(sol.q)
    if floor_z is not None:
        pc[..., 2] = floor_z
    F = np.zeros((T, len(sides), 3))
    Pc = np.full((T, len(sides), 3), np.nan)
    tau = np.zeros((T, len(sides)))
    for j, sl in enumerate(pb.slices):
        Fj, pj, tj = foot_loads_from_point_forces(sol.f_pts[:, sl], pc[:, sl], con.floor)
        F[:, j], Pc[:, j], tau[:, j] = Fj, pj, tj
        if measured is not None and sides[j] in measured.sides:
            k = measured.sides.index(sides[j])
            on = on_plate[:, j]
            F[on, j], Pc[on, j], tau[on, j] = measured.f_W[on, k], measured.p_WCp[on, k], measured.free_moment[on, k]
            both = on & np.any(sol.f_pts[:, sl] != 0.0, axis=(1, 2))  # on a plate, with points beyond it (point_on_plate)
            if both.any():
                Wp = plate_wrench(measured.f_W[both, k], measured.p_WCp[both, k], np.nan_to_num(measured.free_moment[both, k]),
                                  np.zeros((int(both.sum()), 3)))
                Ft = measured.f_W[both, k] + Fj[both]
                Mt = Wp[:, :3] + np.cross(pc[both][:, sl], sol.f_pts[both][:, sl]).sum(axis=1)
                p_b, tau_b = cop_from_wrench(Ft, Mt, con.floor)
                F[both, j], Pc[both, j], tau[both, j] = Ft, p_b, tau_b
    in_contact = F[:, :, 2] > 1.0
    return ContactLoads(times=times, sides=sides, bodies=tuple(model.contacts[s].body for s in sides), f_W=F, p_WCp=Pc, free_moment=tau,
                        in_contact=in_contact, source="consistent", info={"floor_height_m": con.floor, "on_plate": on_plate})


def _parameters_report(model, model_c, par: _BodyParameters, S: _Settings, theta, theta_cov=None) -> dict:
    """``Reconstruction.parameters``.  ``posterior_sd``: each estimated parameter's sd under the last QP's Hessian (the
    stated marker and EOM noise and the priors; the held trunk CoM axis 0) and ``prior_share``: posterior over prior
    variance, near 1 where the data do not inform a parameter (it stays at its prior), near 0 where they determine it.
    The posterior is conditional on the model: an effect the model lacks that the data cannot tell from a parameter
    (a fixed plate-to-marker offset moves the mean horizontal moment as the trunk's fore-aft CoM does) is not in it."""
    dyn = par.dyn
    post = {}
    if theta_cov is not None:
        sd_post = np.sqrt(np.maximum(np.diag(theta_cov), 0.0))
        sd_prior = _parameter_prior_sd(S, len(dyn.segments))[:len(sd_post)]
        if par.long_axis is not None:
            sd_post[1 + par.long_axis] = 0.0
        share = np.where(sd_prior > 0, sd_post**2 / sd_prior**2, np.nan)
        post = {"posterior_sd": {"mass_scale": float(sd_post[0]), "trunk_com_offset_m": [float(v) for v in sd_post[1:4]],
                                 "segment_scale_factors": {b: float(sd_post[4 + k]) for k, b in enumerate(dyn.segments)}},
                "prior_share": {"mass_scale": float(share[0]), "trunk_com_offset_m": [float(v) for v in share[1:4]],
                                "segment_scale_factors": {b: float(share[4 + k]) for k, b in enumerate(dyn.segments)}}}
    at_bound = []  # an estimated parameter held at its bound (to 0.1 % of it)
    if S.estimate_parameters:
        if abs(theta[0]) >= 0.999 * S.mass_bound:
            at_bound.append(f"mass scale {1.0 + theta[0]:.3f} (bound 1 ± {S.mass_bound:g})")
        for j in range(3):
            if j != par.long_axis and abs(theta[1 + j]) >= 0.999 * S.com_bound_m:
                at_bound.append(f"trunk CoM offset {'xyz'[j]} {1000 * theta[1 + j]:+.1f} mm (bound ± {1000 * S.com_bound_m:g} mm)")
        for k, b in enumerate(dyn.segments):
            if abs(theta[4 + k]) >= 0.999 * S.segment_bound:
                at_bound.append(f"segment factor {b} {1.0 + theta[4 + k]:.3f} (bound 1 ± {S.segment_bound:g})")
    return {
        "mass_scale": float(1.0 + theta[0]),
        "at_bound": at_bound,
        "total_mass_kg": {"before": float(model.total_mass), "after": float(model_c.total_mass)},
        "trunk_body": par.trunk,
        "trunk_com_offset_m": [float(v) for v in theta[1:4]],
        "trunk_com_axes_estimated": [j for j in range(3) if j != par.long_axis] if S.estimate_parameters else [],
        "trunk_com_before_m": [float(v) for v in dyn.trunk_com0],
        "estimated": bool(S.estimate_parameters),
        "priors": {"mass_scale_sd": S.mass_prior_sd, "mass_scale_bound": S.mass_bound, "trunk_com_sd_m": S.com_prior_sd,
                   "trunk_com_bound_m": S.com_bound_m, "segment_scale_sd": S.segment_prior_sd, "segment_scale_bound": S.segment_bound},
        "segment_scale_factors": {b: float(1.0 + theta[4 + k]) for k, b in enumerate(dyn.segments)},
        "segment_mass_scale": {b: float(v) for b, v in dyn.scales(theta).items()},
        "segment_mass_kg": {b: {"before": float(dyn.m0[b][0]), "after": float(model_c.body_inertia(b)[0])} for b in dyn.m0},
        **post,
    }


def _info_report(model, kinematics, measured, pb: _Problem, acc: _AccelerationWeights, con: _Contacts, S: _Settings,
                 sol: _Solution, marker_rms0, marker_rms1, times, wall) -> dict:
    """``Reconstruction.info``."""
    d_rms, rot = _coordinate_rms_change(model, kinematics, sol.q)
    out = {}
    if S.known_loads == "split":
        # Where the split's contacts and the solve's differ (the split decided its own from the input kinematics; the
        # solve re-detects them from its own): the split's load is applied either way, the foot gets no free force.
        loaded = measured.f_W[:, :, 2] > 1.0
        touching = np.stack([sol.active[:, sl].any(axis=1) for sl in pb.slices], axis=1)
        out["split_contacts"] = {"loaded_not_in_contact_frames": {s: int(np.sum(loaded[:, j] & ~touching[:, j])) for j, s in enumerate(pb.sides)},
                                 "in_contact_unloaded_frames": {s: int(np.sum(~loaded[:, j] & touching[:, j])) for j, s in enumerate(pb.sides)}}
    last = sol.history[-1]
    # whether the last QP was solved to its minimum (its active set settled): then either stationarity test certifies the
    # point; otherwise the iteration ended on the whole step, below ``tolerance``, of a QP that did not settle
    certified = bool(last["qp_settled"])
    if not certified:
        warnings.warn(f"{pb.src}: the consistent reconstruction ended where its last QP's step is below the tolerance, but that QP's "
                      "friction-facet active set did not settle: the result obeys the equations of motion and the contact "
                      "constraints to their tolerances, yet a lower cost (closer markers, smoother motion) may exist", stacklevel=3)
    return {
        **out,
        "converged": True,
        "stationarity_certified": certified,
        "iterations": len(sol.history),
        "history": sol.history,
        "solve_time_s": wall,
        "eom_frames": "interior frames (the first and last frame have one-sided accelerations and are not constrained)",
        "marker_rms_m": {"before": marker_rms0, "after": marker_rms1},
        "coordinate_rms_change": {n: float(np.rad2deg(v) if r else v) for n, v, r in zip(model.coordinate_names, d_rms, rot)},
        "coordinate_rms_change_units": {n: ("deg" if r else "m") for n, r in zip(model.coordinate_names, rot)},
        "max_rotation_rms_change_deg": float(np.rad2deg(np.max(d_rms[rot]))) if rot.any() else 0.0,
        "ground_velocity_mps": [float(v) for v in con.v_g[:2]],
        "floor_height_m": con.floor,
        "options": {"mu": S.mu, "facet_heading_rad": S.facet_heading, "cutoff_hz": float(acc.fc), "jerk_rolloff": acc.jerk, "marker_sd_m": S.marker_sd_m, "floor_tolerance_m": S.floor_tolerance_m,
                    "slide_speed_mps": S.slide_speed_mps, "measured_loads": S.known_loads == "measured", "known_loads": S.known_loads},
        "n_frames": pb.T,
        "retimed_max_shift_s": float(np.max(np.abs(times - pb.times))),
        "held_coordinates": [n for n, h in zip(model.coordinate_names, acc.held) if h],
        "n_point_force_variables": int(sol.nf),
        "eom_penalty_continuation": sol.continuation,
    }


def _eom_residual(dyn, model, times, q, spl, cprob, f_pts, W_pl, floor_z=None):
    """``W_req − W_contact − W_plates`` (T, 6), N·m and N, about the world origin, with the spline's ``q̇``, ``q̈``."""
    W = dyn.wrench(model, times, q, *spl.derivatives(q))
    pc, _ = cprob.fk(q)
    if floor_z is not None:
        pc[..., 2] = floor_z
    Wc = np.zeros_like(W)
    Wc[:, 3:] = f_pts.sum(axis=1)
    Wc[:, :3] = np.cross(pc, f_pts).sum(axis=1)
    return W - Wc - W_pl


def _check_plates_under_feet(model, q, measured, max_distance, src):
    for a in measured.info.get("assignment", []) or []:
        d = a.get("distance_m")
        side = a.get("side")
        if isinstance(d, dict):
            d = d.get(side)
        if d is not None and np.isfinite(d) and d > max_distance:
            raise SolveError(f"{src}: plate {a.get('plate')} is loaded from {a.get('t0', float('nan')):.3f} to {a.get('t1', float('nan')):.3f} s "
                             f"but no foot is near it (nearest sole point {d:.2f} m from its centre of pressure); check the plate "
                             "calibration and the plate/marker synchronisation, or run without --grf measured")


def _check_loads_under_feet(times, pc, slices, sides, measured, on_plate, BW, max_distance, src):
    """Refuse measured loads applied where the foot they are assigned to is not.

    For each foot, over the frames its measured load carries more than 10 % BW (where a plate's centre of pressure is
    reliable), the horizontal distance from the measured CoP to the nearest of the foot's sole points at the same
    frame; more than a tenth of those frames beyond ``max_distance`` means a loaded plate under no foot (or loads and
    markers out of sync), which no motion can balance.
    """
    for j, s in enumerate(sides):
        if s not in measured.sides:
            continue
        k = measured.sides.index(s)
        heavy = on_plate[:, j] & (measured.f_W[:, k, 2] > 0.1 * BW)
        if heavy.sum() < 3:
            continue
        d = np.min(np.linalg.norm(pc[heavy][:, slices[j], :2] - measured.p_WCp[heavy, k, None, :2], axis=2), axis=1)
        far = d > max_distance
        if far.mean() > 0.1:
            tf = times[heavy][far]
            raise SolveError(f"{src}: the measured load of the {s} foot is {np.median(d[far]):.2f} m (median) from its sole in "
                             f"{int(far.sum())} of {int(heavy.sum())} loaded frames ({tf[0]:.3f}-{tf[-1]:.3f} s): a loaded plate under no "
                             "foot; check the plate/marker synchronisation (the same time origin and rate), the plate calibration "
                             "and the plate assignment, or run without --grf measured")


def _infeasibility_hint(measured, known_loads="measured") -> str:
    if known_loads == "split":
        return ("the split's loads (no_plate_loads='split') cannot be balanced by a motion near the input kinematics; use "
                "no_plate_loads='free' or the split's loads with the input kinematics (grf_estimated.mot)")
    if measured is not None:
        return ("the measured loads cannot be balanced by the motion with the contacts the kinematics allow; check the plate/marker "
                "synchronisation and that every loaded plate is under a foot")
    return "the motion needs ground forces outside the friction cones of the feet in contact; check the contact detection and the markers"
