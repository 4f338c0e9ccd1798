"""Statistics of rollouts: mean det J, mean trajectories, psi and chi (Fig. 3), errors, effort."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_points
from locsec.core import information
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim.results import Rollout

__all__ = [
    "FINAL_OFFSET_WARNING",
    "SUMMARY_FIELDS",
    "adversary_rmse",
    "arrived",
    "chi",
    "control_effort",
    "deviation_per_run",
    "effort_per_run",
    "final_offset",
    "final_offset_per_run",
    "goal_offset_per_run",
    "mean_det_j",
    "mean_rmse_se",
    "mean_trajectory",
    "mission_warning",
    "nominal_path_length",
    "pcrb",
    "pcrb_se",
    "posterior_crb",
    "psi",
    "rmse_se",
    "sem_det_j",
    "smoothed_rmse",
    "summary",
]

FloatArray = NDArray[np.float64]

#: ``run`` and ``compare`` warn when a controller's :func:`final_offset` exceeds this fraction
#: of the nominal path length (:func:`nominal_path_length`).
FINAL_OFFSET_WARNING = 0.25


def mean_det_j(result: Rollout) -> FloatArray:
    """``E det J(p_t)`` over runs, shape ``(T+1,)`` (Fig. 2(b))."""
    return result.det_j.mean(axis=0)


def sem_det_j(result: Rollout) -> FloatArray:
    """Monte Carlo standard error of :func:`mean_det_j`, shape ``(T+1,)``."""
    return _sem(result.det_j)


def mean_trajectory(result: Rollout) -> FloatArray:
    """``E p_t`` over runs, shape ``(T+1, 2)`` (Fig. 2(a))."""
    return result.states[..., :2].mean(axis=0)


def psi(nominal: Rollout, secrecy: Rollout) -> float:
    """Largest reduction of the expected FIM determinant (Fig. 3, left axis).

    ``psi = max_t (E det J(p^n_t) - E det J(p^o_t))``: positive when the secrecy policy lowers the
    adversary's information at some step. (The letter prints the difference the other way round;
    it calls psi a reduction, which is this sign.)
    """
    return float(np.max(mean_det_j(nominal) - mean_det_j(secrecy)))


def chi(nominal: Rollout, secrecy: Rollout) -> float:
    """Largest distance between the mean trajectories (Fig. 3, right axis).

    ``chi = max_t || E p^o_t - E p^n_t ||``.
    """
    gap = mean_trajectory(secrecy) - mean_trajectory(nominal)
    return float(np.max(np.linalg.norm(gap, axis=-1)))


def adversary_rmse(result: Rollout) -> FloatArray:
    """Position RMSE of the adversary's MMSE estimate per step, shape ``(T+1,)``."""
    return np.sqrt(_squared_errors(result).mean(axis=0))


def smoothed_rmse(result: Rollout) -> FloatArray:
    """Position RMSE per step of the adversary's smoothed track (``Rollout.smoothed``: what
    it knows of each position after the whole mission), shape ``(T+1,)``."""
    if result.smoothed is None:
        raise ValidationError("result.smoothed", None, "is not recorded in this rollout")
    return np.sqrt(_squared_errors(result, result.smoothed).mean(axis=0))


def _squared_errors(result: Rollout, estimates: FloatArray | None = None) -> FloatArray:
    est = result.estimates if estimates is None else estimates
    err = est[..., :2] - result.states[..., :2]
    return np.sum(err * err, axis=-1)  # (R, T+1)


def _sem(values: FloatArray) -> FloatArray:
    """Standard error of the mean over the first axis (NaN with fewer than two runs: one run
    says nothing of the spread, and 0 would read as a certain value)."""
    n = values.shape[0]
    if n < 2:
        return np.full(values.shape[1:], np.nan)
    return values.std(axis=0, ddof=1) / np.sqrt(n)


def rmse_se(result: Rollout) -> FloatArray:
    """Standard error of :func:`adversary_rmse` per step, by the delta method:
    ``SE(sqrt(m)) = SE(m) / (2 sqrt(m))`` with ``m`` the mean squared error (0 where RMSE is 0).
    """
    sq = _squared_errors(result)
    rmse = np.sqrt(sq.mean(axis=0))
    return np.divide(_sem(sq), 2 * rmse, out=np.where(rmse > 0, np.nan, 0.0), where=rmse > 0)


def mean_rmse_se(result: Rollout, estimates: FloatArray | None = None) -> float:
    """Standard error of ``mean_rmse`` (the mean of :func:`adversary_rmse` over ``t = 1..T``):
    the delta method on each run's influence ``mean_t e_rt^2 / (2 RMSE_t)``. ``estimates``
    (default ``result.estimates``): another track, e.g. ``result.smoothed``."""
    sq = _squared_errors(result, estimates)[:, 1:]
    rmse = np.sqrt(sq.mean(axis=0))
    if sq.shape[1] == 0 or np.any(rmse == 0):
        return 0.0 if result.runs > 1 else math.nan
    influence = np.mean(sq / (2 * rmse), axis=1)
    return float(_sem(influence[:, None])[0])


def pcrb_se(result: Rollout) -> FloatArray:
    """Standard error over runs of :func:`pcrb` per step."""
    if result.pcrb is None:
        raise ValidationError("result.pcrb", None, "is not recorded in this rollout")
    return _sem(result.pcrb)


def effort_per_run(result: Rollout) -> FloatArray:
    """``sum_t ||delta_t||^2`` of each run, shape ``(R,)``."""
    return np.sum(result.deltas**2, axis=(1, 2))


def control_effort(result: Rollout) -> float:
    """Mean over runs of ``sum_t ||delta_t||^2``."""
    return float(np.mean(effort_per_run(result)))


def _twin_states(result: Rollout, nominal: Rollout | None) -> FloatArray:
    """Each run's nominal twin ``(R, T+1, 4)``: ``result.twin``, else the nominal rollout's runs
    (the same seed: the same disturbances run by run)."""
    if result.twin is not None:
        return result.twin
    if nominal is None:
        raise ValidationError("result.twin", None, "is not recorded: give the nominal rollout")
    if nominal.states.shape != result.states.shape:
        raise ValidationError(
            "nominal",
            nominal.states.shape,
            f"must have the runs and steps of the result ({result.states.shape})",
        )
    return nominal.states


def deviation_per_run(result: Rollout, nominal: Rollout | None = None) -> FloatArray:
    """Each run's largest distance from its nominal twin, ``max_t ||p_t - p^n_t||``, ``(R,)``.

    The twin is the nominal policy's run on the same common random numbers
    (:attr:`~locsec.sim.results.Rollout.twin`; or ``nominal``'s run of the same index). This is
    the effort a run spends on secrecy, in metres: unlike the letter's :func:`chi` (a distance
    between *mean* paths), runs that scatter in different directions cannot hide it.
    """
    gap = result.states[..., :2] - _twin_states(result, nominal)[..., :2]
    return np.max(np.linalg.norm(gap, axis=-1), axis=1)


def final_offset_per_run(result: Rollout, nominal: Rollout | None = None) -> FloatArray:
    """Each run's final distance from its nominal twin ``||p_T - p^n_T||``, ``(R,)``."""
    gap = result.states[:, -1, :2] - _twin_states(result, nominal)[:, -1, :2]
    return np.linalg.norm(gap, axis=-1)


def goal_offset_per_run(result: Rollout) -> FloatArray:
    """Each run's final distance from the mission's end point ``||p_T - goal||``, ``(R,)``
    (:attr:`~locsec.sim.results.Rollout.goal`)."""
    if result.goal is None:
        raise ValidationError("result.goal", None, "is not recorded in this rollout")
    return np.linalg.norm(result.states[:, -1, :2] - result.goal, axis=-1)


def arrived(result: Rollout) -> float:
    """Fraction of runs whose final position lies within the mission's radius of its end point
    (:class:`locsec.models.mission.Mission`).

    NaN without a mission radius (``arrive_within = inf``, the letter's scenario): every run
    would "arrive" within an infinite radius, however far it ends, so the share says nothing;
    read the per-run ``final_offset`` there.
    """
    if not np.isfinite(result.arrive_within):
        return float("nan")
    return float(np.mean(goal_offset_per_run(result) <= result.arrive_within))


def nominal_end(nominal: Rollout) -> FloatArray:
    """The nominal policy's end point: its mean final position ``E p^n_T``, shape ``(2,)``."""
    return mean_trajectory(nominal)[-1]


def nominal_path_length(nominal: Rollout) -> float:
    """Length of the nominal mean trajectory ``sum_t ||E p^n_{t+1} - E p^n_t||`` (metres)."""
    return float(np.sum(np.linalg.norm(np.diff(mean_trajectory(nominal), axis=0), axis=-1)))


def final_offset(result: Rollout, nominal: Rollout | None = None) -> float:
    """Mean over runs of the final distance from the nominal twin (metres):
    ``mean_r || p^r_T - p^{n,r}_T ||`` (:func:`final_offset_per_run`), how far a secrecy
    policy leaves the agent from where its mission would have ended (0 for the nominal)."""
    return float(np.mean(final_offset_per_run(result, nominal)))


def mission_warning(
    label: str | dict[str, Rollout], result: Rollout | None, nominal: Rollout
) -> str | None:
    """A warning when a policy's :func:`final_offset` exceeds :data:`FINAL_OFFSET_WARNING`
    times the nominal path length (the controller abandons the mission), else None.

    ``label`` and ``result`` name one policy; or ``label`` is a dict ``{label: Rollout}`` (and
    ``result`` None) and the one warning lists every policy of it that abandons the mission.
    """
    if isinstance(label, dict):
        policies = label
    else:
        assert result is not None  # one policy: its label and its result
        policies = {label: result}
    length = nominal_path_length(nominal)
    offsets = {k: final_offset(r, nominal) for k, r in policies.items()}
    far = {k: v for k, v in offsets.items() if v > FINAL_OFFSET_WARNING * length}
    if not far:
        return None
    listed = ", ".join(f"{k} {v:.1f} m" for k, v in far.items())
    # One short line: leaving the mission is what the letter's controller does where no mission
    # is asked (its summary says so too), a property to know, not an alarm.
    return (
        f"mean end offset from the nominal end over {FINAL_OFFSET_WARNING:.0%} of its "
        f"{length:.1f} m path: {listed} ([mission] arrive_within requires arrival)"
    )


#: The scalar fields of :func:`summary` (those marked * need the nominal rollout).
SUMMARY_FIELDS = (
    "sum_det_j",
    "mean_det_j",
    "effort",
    "effort_median",
    "effort_p90",
    "sum_det_j_se",
    "final_rmse",
    "final_rmse_se",
    "mean_rmse",
    "mean_rmse_se",
    "converged_fraction",
    "stuck_fraction",
    "min_plan_clearance (only with plans)",
    "smoothed_rmse (only with a smoothed track)",
    "infeasible_fraction, unsafe_state_fraction, looked_ahead_fraction, max_slack (only with "
    "safety constraints)",
    "min_zone_clearance, zone_entries, min_segment_clearance, segment_entries (only with "
    "keep-out zones)",
    "smoothed_rmse_se (only with a smoothed track)",
    "final_pcrb (only with pcrb)",
    "final_pcrb_se (only with pcrb)",
    "mean_pcrb (only with pcrb)",
    "deviation, deviation_p90, final_offset, final_offset_p90 (with the twin or *)",
    "arrived, goal_offset (with the mission's end point)",
    "off_mission_fraction (only with a mission)",
    "psi*",
    "chi*",
)


def summary(result: Rollout, nominal: Rollout | None = None) -> dict[str, float]:
    """Scalar summary of a rollout (and, given the nominal rollout, psi, chi, final offset).

    ``effort`` is the mean over runs of ``sum_t ||delta_t||^2``; a few outlier runs can dominate
    it, so its median and 90th percentile are reported beside it. ``converged_fraction`` is the
    fraction of decisions whose solver met its optimality measure, ``stuck_fraction`` the
    fraction whose line search failed (both over all runs and steps), ``min_plan_clearance``
    the smallest distance from a node of any planned position (``inf``: no plans).
    ``smoothed_rmse`` is the mean over ``t = 1..T`` of :func:`smoothed_rmse` (present when the
    rollout recorded a smoothed track). With safety constraints: ``infeasible_fraction`` (of
    decisions whose constraints could not all hold), ``unsafe_state_fraction`` (of decisions
    taken in a true state outside the filter's invariant set, ``Rollout.unsafe_state``, where
    recorded), ``looked_ahead_fraction`` (of decisions whose one-step answer the filter's
    look-ahead replaced, ``Rollout.looked_ahead``, where recorded), ``max_slack`` (the
    infeasible decisions' largest violation, m/s^2),
    ``min_zone_clearance`` (the smallest signed distance of any true position from any
    keep-out zone, m) and ``zone_entries`` (runs that entered a zone at a sample), and the
    same over the segments between samples, ``min_segment_clearance`` and ``segment_entries``.
    ``final_pcrb`` and ``mean_pcrb`` (over ``t = 1..T``) are :func:`pcrb` at the last step and
    on average, present when the rollout recorded ``pcrb``. Every ``*_se`` is a Monte Carlo
    standard error over the runs (NaN with a single run).

    Effort per run, each run against its nominal twin on the same common random numbers
    (:attr:`~locsec.sim.results.Rollout.twin`, or ``nominal``'s runs): ``deviation`` (the mean over
    runs of a run's largest distance from its twin, :func:`deviation_per_run`) and its 90th
    percentile, ``final_offset`` (the mean final distance from the twin) and its 90th
    percentile; ``arrived`` (the fraction of runs ending within the mission's radius of its end
    point, :func:`arrived`), ``goal_offset`` (the mean final distance from that end point) and,
    with a mission, ``off_mission_fraction`` (decisions whose end was out of reach).
    """
    det = mean_det_j(result)
    effort = effort_per_run(result)
    stuck, plan_clearance = result.stuck, result.plan_clearance
    assert stuck is not None and plan_clearance is not None  # Rollout.__post_init__ fills both
    out = {
        "sum_det_j": float(det.sum()),
        "mean_det_j": float(det.mean()),
        "effort": float(effort.mean()),
        "effort_median": float(np.median(effort)),
        "effort_p90": float(np.percentile(effort, 90)),
        "sum_det_j_se": float(_sem(result.det_j.sum(axis=1)[:, None])[0]),
        "final_rmse": float(adversary_rmse(result)[-1]),
        "final_rmse_se": float(rmse_se(result)[-1]),
        "mean_rmse": float(adversary_rmse(result)[1:].mean()),
        "mean_rmse_se": mean_rmse_se(result),
        "converged_fraction": float(result.converged.mean()),
        "stuck_fraction": float(stuck.mean()),
    }
    clearance = plan_clearance[np.isfinite(plan_clearance)]
    if clearance.size:
        out["min_plan_clearance"] = float(clearance.min())
    if result.infeasible is not None:
        slack = result.slack
        assert slack is not None  # recorded with infeasible (the safety filter's)
        out["infeasible_fraction"] = float(result.infeasible.mean())
        if result.unsafe_state is not None:
            out["unsafe_state_fraction"] = float(result.unsafe_state.mean())
        if result.looked_ahead is not None:
            out["looked_ahead_fraction"] = float(result.looked_ahead.mean())
        out["max_slack"] = float(slack.max()) if slack.size else 0.0
        if result.zone_clearance is not None and result.zone_clearance.size:
            out["min_zone_clearance"] = float(result.zone_clearance.min())
            out["zone_entries"] = int(np.sum(result.zone_clearance.min(axis=1) < 0))
        segments = result.segment_clearance
        if segments is not None and segments.size:
            out["min_segment_clearance"] = float(segments.min())
            out["segment_entries"] = int(np.sum(segments.min(axis=1) < 0))
    if result.smoothed is not None:
        out["smoothed_rmse"] = float(smoothed_rmse(result)[1:].mean())
        out["smoothed_rmse_se"] = mean_rmse_se(result, result.smoothed)
    if result.pcrb is not None:
        bound = pcrb(result)
        out["final_pcrb"] = float(bound[-1])
        out["final_pcrb_se"] = float(pcrb_se(result)[-1])
        out["mean_pcrb"] = float(bound[1:].mean()) if bound.size > 1 else float(bound[0])
    if result.twin is not None or nominal is not None:
        dev = deviation_per_run(result, nominal)
        end = final_offset_per_run(result, nominal)
        out["deviation"] = float(dev.mean())
        out["deviation_p90"] = float(np.percentile(dev, 90))
        out["final_offset"] = float(end.mean())
        out["final_offset_p90"] = float(np.percentile(end, 90))
    if result.goal is not None:
        out["arrived"] = arrived(result)
        out["goal_offset"] = float(goal_offset_per_run(result).mean())
    if result.off_mission is not None:
        out["off_mission_fraction"] = float(result.off_mission.mean())
    if nominal is not None:
        out["psi"] = psi(nominal, result)
        out["chi"] = chi(nominal, result)
    return out


def pcrb(result: Rollout) -> FloatArray:
    """Mean over runs of the per-run position PCRB ``Rollout.pcrb``, shape ``(T+1,)``.

    Each run's ``sqrt(trace([J_t^{-1}]_pp))`` (:mod:`locsec.core.information`) along its true path,
    for the adversary's prior, model and measurements (an adversary that knows the applied
    inputs). It bounds the position RMSE on average over truths drawn from that prior; when the
    truth is not (the scenarios centre the prior on the true start), the filter can beat it at
    early steps. The mean of the per-run bounds is below their root mean square. Raises
    :class:`~locsec.errors.ValidationError` when the rollout has no ``pcrb``.
    """
    if result.pcrb is None:
        raise ValidationError("result.pcrb", None, "is not recorded in this rollout")
    return result.pcrb.mean(axis=0)


def posterior_crb(
    states: FloatArray,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike,
) -> FloatArray:
    """Posterior Cramér-Rao bound of the adversary's state estimate along true trajectories.

    For the linear-Gaussian dynamics of eq. (2) and range measurements (1), the Bayesian
    information recursion (Tichavský et al., 1998) is

    .. math:: \\mathbf{I}_{t+1} = (Q + A \\mathbf{I}_t^{-1} A^T)^{-1}
              + \\mathrm{diag}(\\mathbb{E}\\,J(p_{t+1}), 0),

    with ``J`` the position FIM of the range likelihood the filter uses (eq. (1): information
    ``1 / sigma_j^2`` per node, whatever ``network.rii`` says the secrecy metric should use),
    averaged over the runs' true positions. Returns the bound ``I_t^{-1}`` of shape
    ``(T+1, 4, 4)``; ``sqrt(trace of its position block)`` bounds the adversary's position RMSE.
    Computed by :func:`locsec.core.information.expected_posterior_bound` (singular ``Q`` allowed);
    :func:`locsec.core.information.posterior_bound` gives the per-run bounds.

    Parameters
    ----------
    states : ndarray, shape (R, T+1, 4)
        True states of the runs (e.g. ``Rollout.states``).
    network, dynamics
        The measurement and motion models the adversary uses.
    prior_std : array_like, shape (4,)
        Standard deviations of the adversary's Gaussian prior (each > 0: the bound needs an
        invertible prior covariance).
    """
    states = as_points("states", states, 4)
    if states.ndim != 3:
        raise ValidationError("states", states, f"must have shape (R, T+1, 4), got {states.shape}")
    return information.expected_posterior_bound(states[..., :2], network, dynamics, prior_std)
