"""The closed-loop transition, batched over runs: the one step every driver takes.

:class:`ClosedLoop` holds ``R`` runs between two decisions; :meth:`ClosedLoop.head` forms the
agent's inputs of step ``t`` and :meth:`ClosedLoop.advance` applies a decision (Section III):

1. the agent's own estimate ``x_hat_t = x_t + e_t`` and the nominal input
   ``pi_t = pi(t, x_hat_t)`` (:meth:`~ClosedLoop.head`);
2. the controller's change (its ``Decision``) kept to the mission
   (:func:`locsec.models.mission.mission_filter`) and made safe (:func:`safety_filter`: the
   one-step projection, then the look-ahead that keeps the next state savable under an input
   limit, :func:`locsec.models.savable.look_ahead`), from the agent's own estimate
   (:func:`applied_change`); ``u_t = pi_t + delta_t``;
3. ``x_{t+1}`` by eq. (2), and the nominal twin (the same step with no secrecy change, on the
   same disturbance);
4. ranges ``r_{t+1}`` by eq. (1) at the true position (each run's true nodes, with uncertain
   nodes) and the adversary's filter step, with its moments;
5. the agent's emulation of that filter (footnote 3): its own copy on ranges it simulates from
   its own estimate of ``p_{t+1}`` (``independent``), or the adversary's own state (oracle).

Its drivers: :func:`locsec.sim.rollout.rollout` (a chunk of runs, the controller deciding),
:class:`locsec.envs.SecrecyEnv` (one run, the action deciding) and
:class:`locsec.envs.SecrecyVectorEnv` (``B`` runs). So an episode is a rollout's run bit for bit.

Randomness (:mod:`locsec.core.streams`): each block of 10 runs has a SeedSequence; its children
are, by index: 0 disturbance, 1 measurement noise, 2 the filter (one child per step), 3 the
controller, 4 the agent's self-localisation error, 5 the emulation's range noise (then the
agent's error at the final step), 6 the emulation's filter (one child per step), 7 the prior
centres, 8 the agent's error at the final step without an emulation, 9 the true nodes. Children
are independent, so adding one changes none of the others.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import AdversaryFilter
from locsec.control.base import Decision
from locsec.core.streams import RunStreams
from locsec.errors import ValidationError
from locsec.models import savable
from locsec.models.mission import Mission, mission_filter, mission_rows, terminal_prediction
from locsec.models.plant import Plant
from locsec.models.robot_safety import robot_safety_filter, robot_unsafe_state
from locsec.models.robot_savable import robot_look_ahead
from locsec.models.vehicles import Unicycle

__all__ = [
    "CHILDREN",
    "ClosedLoop",
    "Transition",
    "active_mission",
    "active_safety",
    "applied_change",
    "filtered_change",
    "moments",
    "prior_centres",
    "safety_filter",
    "step_and_moments",
    "unsafe_state",
    "with_true_nodes",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Children of each block's SeedSequence (module docstring).
CHILDREN = 10
#: Where the zones' first rows leave no feasible change: the changes at whose positions the
#: barriers are linearised again (radii in the units of delta, times as many angles).
SAFETY_TRIAL_RADII = (0.5, 1.0, 2.0)
SAFETY_TRIAL_ANGLES = 8
#: Samples-only zone rows (``[safety] segments = false``) are linearised again at the change
#: applied, at most this many times, until it moves less than ``FIXED_POINT_TOL`` (m/s^2).
FIXED_POINT_ITERATIONS = 100
FIXED_POINT_TOL = 1e-10
#: The safety filter's QP kernel (:func:`locsec.core.qp.solve_qp`): a rollout's batches are one
#: chunk's runs and the QP a small share of its step, so NumPy, without the compiled kernel's
#: one-off compile (the same bits either way).
QP_KERNEL = "numpy"


@dataclass(frozen=True)
class Transition:
    """What one :meth:`ClosedLoop.advance` applied and measured (leading axis ``R``).

    Attributes
    ----------
    nominal : ndarray, shape (R, 2)
        ``pi_t``.
    delta : ndarray, shape (R, 2)
        The change applied (after the mission and the safety filter).
    ranges : ndarray, shape (R, S)
        The adversary's measurements ``r_{t+1}``.
    infeasible, slack : ndarray, shape (R,), or None
        The safety filter's flags and slack (None without safety).
    off_mission : ndarray of bool, shape (R,), or None
        Steps the mission's rows could not be kept (None without a mission).
    unsafe_state : ndarray of bool, shape (R,), or None
        Decisions taken in a true state outside the set the safety filter keeps invariant
        (:func:`unsafe_state`; None without safety).
    looked_ahead : ndarray of bool, shape (R,), or None
        Changes the safety filter's look-ahead replaced (the one-step answer's next state was
        not savable, :func:`locsec.models.savable.look_ahead`; None without safety).
    """

    nominal: FloatArray
    delta: FloatArray
    ranges: FloatArray
    infeasible: BoolArray | None
    slack: FloatArray | None
    off_mission: BoolArray | None
    unsafe_state: BoolArray | None = None
    looked_ahead: BoolArray | None = None


def active_mission(plant: Plant) -> Mission | None:
    """``plant.mission`` when it requires an arrival, else None."""
    mission = getattr(plant, "mission", None)
    return None if mission is None or mission.is_free else mission


def active_safety(plant: Plant) -> Any:
    """``plant.safety`` when it has constraints, else None."""
    safety = plant.safety
    return None if safety is None or safety.is_empty else safety


class ClosedLoop:
    """``R`` runs of the closed loop between two decisions (module docstring).

    Parameters
    ----------
    plant : Plant
        The true world: network, dynamics, nominal policy, ``T``, safety, mission.
    adversary : ParticleFilter or RaoBlackwellisedFilter
        The adversary's filter; the emulation has the same settings.
    start : array_like, shape (4,)
    sizes : list of int
        Runs of each random-stream block (:func:`locsec.core.streams.block_sizes`).
    seeds : list of numpy.random.SeedSequence
        The blocks' seeds, ``SeedSequence(seed).spawn(n_blocks)[k]`` for block ``k``.
    self_std : float
        Standard deviation of the agent's own state-estimate error.
    independent : bool
        The agent runs its own emulation of the filter (else it reads the adversary's).
    covariance : bool
        Compute the adversary's covariance at each step (:attr:`covariance`).
    emulated_covariance : bool
        Compute the emulation's covariance at each step (:attr:`emulated_covariance`).

    Attributes
    ----------
    t : int
        The step about to be taken.
    state, twin : ndarray, shape (R, 4)
        ``x_t`` and the nominal twin's state.
    own, nominal : ndarray
        The agent's estimate ``(R, 4)`` and ``pi_t`` ``(R, 2)`` after :meth:`head`.
    belief, emu_belief : filter states
    estimate, emulated : ndarray, shape (R, 4)
        The adversary's and the emulation's means of ``x_t``.
    covariance, emulated_covariance : ndarray, shape (R, 4, 4), or None
    controller_rng : RunStreams
        The controller's stream (child 3).
    truth : Network or RunNetwork
        What the adversary measures with (each run's true nodes with uncertain nodes).
    true_nodes : ndarray, shape (R, S, 2), or None
    """

    def __init__(
        self,
        plant: Plant,
        adversary: Any,
        start: ArrayLike,
        sizes: list[int],
        seeds: list[np.random.SeedSequence],
        self_std: float,
        independent: bool,
        *,
        covariance: bool = True,
        emulated_covariance: bool = False,
    ) -> None:
        self.plant, self.adversary = plant, adversary
        self.sizes = list(sizes)
        self.runs = runs = sum(self.sizes)
        self.steps = steps = plant.steps
        self.self_std = float(self_std)
        self.independent = bool(independent)
        self._covariance, self._emulated_covariance = covariance, emulated_covariance
        net = plant.network
        self.children = children = [s.spawn(CHILDREN) for s in seeds]
        self.disturbance = self.streams(0).standard_normal((runs, steps, 4))
        self.meas_noise = self.streams(1).standard_normal((runs, steps, net.n_nodes))
        self._filter_seeds = [c[2].spawn(steps + 1) for c in children]
        self.controller_rng = self.streams(3)
        self.self_err = self_std * self.streams(4).standard_normal((runs, steps, 4))
        if self.independent:
            emu_stream = self.streams(5)
            self.emu_noise = emu_stream.standard_normal((runs, steps, net.n_nodes))
            # The agent's own error at the final step (self_err covers the decision steps only).
            self.last_err = self_std * emu_stream.standard_normal((runs, 4))
            self._emu_seeds = [c[6].spawn(steps + 1) for c in children]
        else:
            self.last_err = self_std * self.streams(8).standard_normal((runs, 4))
        # Each run's true nodes (the adversary's; the agent knows only their description).
        self.truth: Any = net
        self.true_nodes: FloatArray | None = None
        self.watcher = adversary
        uncertainty = plant.node_uncertainty
        if uncertainty is not None and not uncertainty.is_exact:
            from locsec.models.uncertain import RunNetwork

            self.true_nodes = uncertainty.draw_runs(net.nodes, self.streams(9), runs)
            self.truth = RunNetwork(net, self.true_nodes)
            self.watcher = with_true_nodes(adversary, self.true_nodes)
        self.safety = active_safety(plant)
        self.mission = active_mission(plant)
        self.t = 0
        self.state = np.broadcast_to(np.asarray(start, dtype=float), (runs, 4)).copy()
        self.twin = self.state.copy()
        # Each run's prior centre (the agent knows the adversary's prior, not its noise).
        center = prior_centres(adversary, children, self.sizes, runs)
        self.belief = adversary.init(self._filter_rng(0), runs, center)
        self.estimate, self.covariance = moments(adversary, self.belief, covariance)
        if self.independent:
            self.emu_belief = adversary.init(self._emu_rng(0), runs, center)
            self.emulated, self.emulated_covariance = moments(
                adversary, self.emu_belief, emulated_covariance
            )
        else:
            self._read_adversary()
        self.own: FloatArray = self.state
        self.nominal: FloatArray = np.zeros((runs, 2))

    # -- the random streams ------------------------------------------------------------------
    def streams(self, which: int) -> RunStreams:
        """The blocks' generators of child ``which``, as one stream over the runs."""
        gens = [np.random.default_rng(c[which]) for c in self.children]
        return RunStreams(gens, self.sizes)

    def _filter_rng(self, t: int) -> RunStreams:
        return RunStreams([np.random.default_rng(f[t]) for f in self._filter_seeds], self.sizes)

    def _emu_rng(self, t: int) -> RunStreams:
        return RunStreams([np.random.default_rng(f[t]) for f in self._emu_seeds], self.sizes)

    def _read_adversary(self) -> None:
        """The oracle emulation: the adversary's own filter state and moments."""
        self.emu_belief = self.belief
        self.emulated = self.estimate
        self.emulated_covariance = self.covariance

    @property
    def done(self) -> bool:
        """Whether the ``T`` steps have been taken."""
        return self.t >= self.steps

    # -- one step ------------------------------------------------------------------------------
    def head(self) -> tuple[FloatArray, FloatArray]:
        """The agent's own estimate ``x_hat_t`` and the nominal input ``pi_t`` of step ``t``
        (at ``t = T``: the final estimate and ``pi(T, x_hat_T)``)."""
        err = self.self_err[:, self.t] if self.t < self.steps else self.last_err
        self.own = self.state + err
        self.nominal = self.plant.policy(self.t, self.own)
        return self.own, self.nominal

    def advance(self, decision: Any, d_max: float, planned: bool = False) -> Transition:
        """Apply ``decision`` at step ``t`` (after :meth:`head`) and move to ``t + 1``.

        Parameters
        ----------
        decision : Decision
            The controller's answer (its ``delta``, or ``target`` for the projections).
        d_max : float
            The box bound ``D`` of the safety and mission projections.
        planned : bool
            The controller plans the arrival itself
            (:func:`locsec.models.mission.plans_arrival`).
        """
        plant, adversary = self.plant, self.adversary
        dyn, t = plant.dynamics, self.t
        pi_t, own = self.nominal, self.own
        delta, bad, short, off, ahead = _applied(
            plant, self.safety, self.mission, t, own, pi_t, decision, d_max, planned, self.self_std
        )
        u = pi_t + delta
        unsafe = None if self.safety is None else unsafe_state(self.safety, dyn, self.state)
        x_next = dyn.step(self.state, u, self.disturbance[:, t])
        # The nominal twin: the same step with no secrecy change (and the same filters).
        twin_own = self.twin + self.self_err[:, t]
        twin_pi = plant.policy(t, twin_own)
        zero = Decision(np.zeros_like(twin_pi))
        twin_delta = applied_change(
            plant,
            self.safety,
            self.mission,
            t,
            twin_own,
            twin_pi,
            zero,
            np.inf,
            False,
            self.self_std,
        )[0]
        self.twin = dyn.step(self.twin, twin_pi + twin_delta, self.disturbance[:, t])
        ranges = self.truth.sample(x_next[:, :2], noise=self.meas_noise[:, t])
        filter_input = adversary.filter_input(u, pi_t)
        self.belief, self.estimate, self.covariance = step_and_moments(
            self.watcher,
            self.belief,
            filter_input,
            ranges,
            self._filter_rng(t + 1),
            self._covariance,
        )
        if self.independent:  # the agent simulates the ranges from its own estimate of p_{t+1}
            err = self.self_err[:, t + 1, :2] if t + 1 < self.steps else self.last_err[:, :2]
            emu_ranges = plant.network.sample(x_next[:, :2] + err, noise=self.emu_noise[:, t])
            self.emu_belief, self.emulated, self.emulated_covariance = step_and_moments(
                adversary,
                self.emu_belief,
                filter_input,
                emu_ranges,
                self._emu_rng(t + 1),
                self._emulated_covariance,
            )
        else:
            self._read_adversary()
        self.state = x_next
        self.t = t + 1
        return Transition(pi_t, delta, ranges, bad, short, off, unsafe, ahead)


# -- the mission and the safety filter -----------------------------------------------------------
def applied_change(
    plant: Plant,
    safety: Any,
    mission: Mission | None,
    t: int,
    own: FloatArray,
    nominal: FloatArray,
    decision: Any,
    d_max: float,
    planned: bool,
    self_std: float,
) -> tuple[FloatArray, Any, Any, Any]:
    """The change the agent applies: the controller's answer kept to the mission
    (:func:`locsec.models.mission.mission_filter`) and made safe (:func:`safety_filter`), from its
    own state estimate. Safety comes first: where the mission's rows and the safe set leave no
    common change, the safe change alone is applied (and the mission flagged).

    Returns the change, the safety filter's infeasible flags and slack (None without safety)
    and the mission's off flags (None without a mission). Without either, the controller's
    ``delta`` itself.
    """
    return _applied(plant, safety, mission, t, own, nominal, decision, d_max, planned, self_std)[:4]


def _applied(
    plant: Plant,
    safety: Any,
    mission: Mission | None,
    t: int,
    own: FloatArray,
    nominal: FloatArray,
    decision: Any,
    d_max: float,
    planned: bool,
    self_std: float,
) -> tuple[FloatArray, Any, Any, Any, Any]:
    """:func:`applied_change` and where the safety filter's look-ahead replaced the change
    (None without safety)."""
    if mission is None and safety is None:
        return decision.delta, None, None, None, None
    if safety is None:
        assert mission is not None  # (not both None: returned above)
        target = decision.delta if decision.target is None else decision.target
        delta, off = mission_filter(
            mission, plant, t, own, nominal, target, d_max, planned, self_std
        )
        return delta, None, None, off, None
    dyn = plant.dynamics
    horizon = (plant.policy, t, plant.steps)  # the robots' look-ahead runs to the mission's end
    delta, infeasible, slack, ahead = filtered_change(
        safety, own, nominal, dyn, d_max, decision, horizon=horizon
    )
    if mission is None:
        return delta, infeasible, slack, None, ahead
    pred = terminal_prediction(plant, t, own, nominal, self_std)
    capped = mission
    if np.isfinite(d_max) and d_max < mission.correction_max:
        capped = Mission(mission.arrive_within, mission.goal, d_max)
    rows = mission_rows(capped, pred, planned)
    joint, bad, short, joint_ahead = filtered_change(
        safety, own, nominal, dyn, d_max, decision, rows, horizon=horizon
    )
    both = ~bad & ~infeasible  # safe and kept to the mission: take it
    delta[both], slack[both], ahead[both] = joint[both], short[both], joint_ahead[both]
    return delta, infeasible, slack, pred.off(capped, delta, planned), ahead


def safety_filter(
    safety: Any,
    own: FloatArray,
    nominal: FloatArray,
    dynamics: Any,
    d_max: float,
    decision: Any,
    extra: tuple[FloatArray, FloatArray] | None = None,
    *,
    look_ahead: bool = True,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """The change applied under ``safety``: the projection of the controller's
    ``Decision.target`` (else its ``delta``) onto the step's safe set (discrete-time HO-CBF
    rows, speed and input limits and the box D; :mod:`locsec.models.safety`), exactly, for every run
    (:func:`locsec.core.qp.solve_qp`). ``extra`` rows ``(A, b)`` (the mission's) join the
    safe set. Rows that cannot all hold get the least-violation change, flagged. Under an input
    limit the answer then passes the look-ahead (``look_ahead``, default on;
    :func:`locsec.models.savable.look_ahead`): where its next state could no longer be kept out,
    the nearest input that keeps it savable replaces it. Returns the change, the flags and the
    slack (:func:`filtered_change` also says where the look-ahead replaced the change)."""
    return filtered_change(
        safety, own, nominal, dynamics, d_max, decision, extra, look_ahead=look_ahead
    )[:3]


def filtered_change(
    safety: Any,
    own: FloatArray,
    nominal: FloatArray,
    dynamics: Any,
    d_max: float,
    decision: Any,
    extra: tuple[FloatArray, FloatArray] | None = None,
    *,
    look_ahead: bool = True,
    horizon: tuple[Any, int, int] | None = None,
) -> tuple[FloatArray, BoolArray, FloatArray, BoolArray]:
    """:func:`safety_filter`, and where its look-ahead replaced the one-step answer ``(R,)``.
    A robot's look-ahead (:func:`locsec.models.robot_savable.robot_look_ahead`) needs the
    nominal policy, the step and the mission's steps, ``horizon = (policy, t, T)``: the box
    ``D`` moves with the nominal (without ``horizon``, none)."""
    if isinstance(dynamics, Unicycle):  # the robots' nonlinear step: exact per turn input
        target = decision.delta if decision.target is None else decision.target
        delta, infeasible, slack = robot_safety_filter(
            safety, dynamics, own, nominal, target, d_max, extra
        )
        if not look_ahead or horizon is None:
            return delta, infeasible, slack, np.zeros(len(delta), bool)
        delta, replaced = robot_look_ahead(safety, dynamics, own, nominal, delta, d_max, *horizon)
        return delta, infeasible, slack, replaced
    delta, infeasible, slack = _projected(safety, own, nominal, dynamics, d_max, decision, extra)
    if not look_ahead:
        return delta, infeasible, slack, np.zeros(len(delta), bool)
    lower, upper, _ = safety.input_box(nominal, d_max)
    delta, replaced = savable.look_ahead(safety, own, nominal, delta, dynamics.dt, (lower, upper))
    return delta, infeasible, slack, replaced


def _projected(
    safety: Any,
    own: FloatArray,
    nominal: FloatArray,
    dynamics: Any,
    d_max: float,
    decision: Any,
    extra: tuple[FloatArray, FloatArray] | None,
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """The one-step projection of :func:`safety_filter` (no look-ahead)."""
    from locsec.core.qp import solve_qp

    def joined(cons: Any, runs: Any = slice(None)) -> Any:
        if extra is None:
            return cons
        a = np.concatenate([cons.A, extra[0][runs]], axis=1)
        return cons._replace(A=a, b=np.concatenate([cons.b, extra[1][runs]], axis=1))

    cons = joined(safety.constraints(own, nominal, dynamics, d_max))
    target = decision.delta if decision.target is None else decision.target
    result = solve_qp(target, cons.A, cons.b, cons.lower, cons.upper, QP_KERNEL)
    delta, infeasible, slack = result.delta, result.infeasible.copy(), result.slack.copy()
    # A zone's row is its barrier's tangent at the nominal prediction. Where those rows leave no
    # feasible change (e.g. the prediction lies past a disc's centre, so the tangent points
    # through it), the tangents at other changes are tried: the least-violation change, then a
    # circle of changes (a symmetric approach keeps the least violation on the symmetry line).
    # Any tangent is a sufficient condition (the signed distance is convex), so a feasible answer
    # is safe; the one nearest to the controller's target is taken.
    needs = np.flatnonzero(infeasible & ~cons.conflict)
    if not safety.keep_out or needs.size == 0:
        relinearised(safety, own, nominal, dynamics, d_max, target, delta, ~infeasible, joined)
        return delta, infeasible | cons.conflict, slack
    x, pi, goal = own[needs], nominal[needs], target[needs]
    best = np.full(needs.size, np.inf)
    found = delta[needs].copy()
    angles = 2.0 * np.pi * np.arange(SAFETY_TRIAL_ANGLES) / SAFETY_TRIAL_ANGLES
    circle = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    trials = [delta[needs]] + [
        np.broadcast_to(r * c, goal.shape) for r in SAFETY_TRIAL_RADII for c in circle
    ]
    for at in trials:
        rows = joined(safety.constraints(x, pi, dynamics, d_max, at=at), needs)
        second = solve_qp(goal, rows.A, rows.b, rows.lower, rows.upper, QP_KERNEL)
        distance = np.linalg.norm(second.delta - goal, axis=-1)
        take = ~second.infeasible & (distance < best)
        found[take], best[take] = second.delta[take], distance[take]
    ok = np.isfinite(best)
    delta[needs[ok]], slack[needs[ok]], infeasible[needs[ok]] = found[ok], 0.0, False
    relinearised(safety, own, nominal, dynamics, d_max, target, delta, ~infeasible, joined)
    return delta, infeasible | cons.conflict, slack


def relinearised(
    safety: Any,
    own: FloatArray,
    nominal: FloatArray,
    dynamics: Any,
    d_max: float,
    target: FloatArray,
    delta: FloatArray,
    feasible: BoolArray,
    joined: Any,
) -> None:
    """The samples-only zone rows linearised at the position the change leads to, to a fixed
    point: ``delta`` ``(R, 2)`` is overwritten, on the ``feasible`` runs, by the projection of
    ``target`` onto the rows' tangents at ``p^ + dt delta``, again until it moves less than
    ``FIXED_POINT_TOL`` (at most ``FIXED_POINT_ITERATIONS`` times). Each tangent lies below the
    convex signed distance and is exact at ``delta``, so ``delta`` stays feasible for the next
    rows and every iterate is safe and no farther from the target (sequential convex
    projection); the fixed point meets the exact barrier condition's first-order optimality
    (``tests/sim/test_fixed_point.py``). The segment rows are exact in ``delta``: nothing to do."""
    from locsec.core.qp import solve_qp

    if not safety.keep_out or safety.segments:
        return
    run = np.flatnonzero(feasible)
    if run.size:  # first at the target's own position (for a disc alone: the exact answer)
        rows = joined(
            safety.constraints(own[run], nominal[run], dynamics, d_max, at=target[run]), run
        )
        new = solve_qp(target[run], rows.A, rows.b, rows.lower, rows.upper, QP_KERNEL)
        closer = ~new.infeasible & (
            np.linalg.norm(new.delta - target[run], axis=-1)
            < np.linalg.norm(delta[run] - target[run], axis=-1)
        )
        delta[run[closer]] = new.delta[closer]
    for _ in range(FIXED_POINT_ITERATIONS):
        if run.size == 0:
            return
        rows = joined(
            safety.constraints(own[run], nominal[run], dynamics, d_max, at=delta[run]), run
        )
        new = solve_qp(target[run], rows.A, rows.b, rows.lower, rows.upper, QP_KERNEL)
        good = ~new.infeasible
        move = np.linalg.norm(new.delta - delta[run], axis=-1)
        delta[run[good]] = new.delta[good]
        run = run[good & (move > FIXED_POINT_TOL)]


def unsafe_state(safety: Any, dynamics: Any, state: FloatArray) -> BoolArray:
    """Where the true state ``x_t`` ``(R, 4)`` of a decision lies outside the set the safety
    filter keeps invariant, ``(R,)`` (:meth:`locsec.models.safety.Safety.unsafe_state`): the
    position ``p_{t+1}`` no input can move any more is fixed by the state (eq. (2), or the
    robot's own Euler step, :func:`locsec.models.robot_safety.robot_unsafe_state`), so a
    disturbance that pushed the agent there has broken the guarantee, whatever the decision."""
    if isinstance(dynamics, Unicycle):
        return robot_unsafe_state(safety, dynamics, state)
    return safety.unsafe_state(state, dynamics.dt)


# -- the filters -------------------------------------------------------------------------------
def with_true_nodes(adversary: Any, true_nodes: FloatArray) -> Any:
    """``adversary`` measuring with each run's true nodes ``(R, S, 2)``."""
    from locsec.models.uncertain import RunNetwork

    if not isinstance(adversary, AdversaryFilter):
        raise ValidationError(
            "adversary",
            type(adversary).__name__,
            "filters with one node set; with uncertain nodes (a node set per run) use locsec's "
            "ParticleFilter or RaoBlackwellisedFilter",
        )
    # RunNetwork: one node set per run, the filters' Network interface (not a subclass of it)
    return replace(adversary, network=RunNetwork(adversary.network, true_nodes))  # type: ignore[arg-type]


def prior_centres(adversary: Any, children: list, sizes: list[int], runs: int) -> FloatArray | None:
    """Each run's prior centre (``prior_center="drawn"``), from the blocks' child 7."""
    if adversary.prior_center != "drawn":
        return None
    stream = RunStreams([np.random.default_rng(c[7]) for c in children], sizes)
    return adversary.prior_mean + stream.standard_normal((runs, 4)) * adversary.prior_std


def moments(adversary: Any, belief: Any, covariance: bool = True) -> tuple[Any, Any]:
    """Estimate (and covariance) of ``belief``: a locsec filter's ``moments`` (with its
    kernel), another adversary's (Stone Soup's) ``estimate`` and ``covariance``."""
    if isinstance(adversary, AdversaryFilter):
        return adversary.moments(belief, covariance)
    return adversary.estimate(belief), (adversary.covariance(belief) if covariance else None)


def step_and_moments(
    adversary: Any, belief: Any, u: Any, ranges: Any, rng: Any, covariance: bool = True
) -> tuple[Any, Any, Any]:
    """One step and the new belief's moments: a locsec filter's ``step_and_moments`` (the
    compiled kernel computes them in the step's pass), else ``step`` then :func:`moments`."""
    if isinstance(adversary, AdversaryFilter):
        return adversary.step_and_moments(belief, u, ranges, rng, covariance)
    new = adversary.step(belief, u, ranges, rng)
    return (new, *moments(adversary, new, covariance))
