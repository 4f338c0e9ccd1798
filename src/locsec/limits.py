"""Limits of inputs: magnitude bounds of scenario values, file sizes, and memory estimates.

Every number of a scenario (and every CLI option that overrides one) is checked against a bound
at the boundary, chosen so that the whole computation stays within the range of double-precision
floats (about 1e308) whatever values inside the bounds are combined:

- with ``sigma >= 1e-6`` the Fisher weights are ``lambda = 1/sigma^2 <= 1e12``; ``det J`` is at most
  ``(S lambda)^2`` and its gradient, with a node counted as coinciding within 1e-12 times the
  layout's scale (:mod:`locsec.fisher`; at least 1e-12 m for layouts of at least 1 m), at most
  about ``S^2 lambda^2 / 1e-12`` per metre of scale: below 1e50 for the ~5e4 nodes a 1 MiB file
  can hold;
- ``alpha <= 1e6`` keeps the secrecy change below about 1e56 m, so that positions stay below
  about ``steps^2 dt`` times that (< 1e73 m) and squared distances, log-likelihoods
  (``d^2 / sigma^2``) and quadratic costs below 1e170;
- coordinates, speeds, inputs and standard deviations of at most 1e6 (variances 1e12) are far
  inside that range too, and ``dt`` in [1e-6, 1e3] and ``steps <= 1e5`` bound the growth of a
  position by the dynamics (2).

The bounds are a contract, not an estimate: a results file is written only when every number in
it is finite (:func:`locsec.io.check_finite`), so a combination that still overflows stops with an
error instead of a file with NaN in it.

Work is refused before it starts when its estimated memory exceeds the limit
(:func:`memory_limit`: 80 % of the machine's memory unless set, e.g. with ``--max-memory``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

from locsec.errors import LocsecError

__all__ = [
    "BOUNDS",
    "MAX_FILE_BYTES",
    "MAX_SWEEP_POINTS",
    "MAX_TOML_DEPTH",
    "Bound",
    "Estimate",
    "check_memory",
    "estimate_rollouts",
    "memory_limit",
    "set_memory_limit",
]

#: Largest scenario or sweep file read, in bytes (1 MiB).
MAX_FILE_BYTES = 2**20
#: Deepest nesting of tables and arrays in a TOML file.
MAX_TOML_DEPTH = 32
#: Most points of one sweep (counted from the grid sizes before any point is built).
MAX_SWEEP_POINTS = 100_000


@dataclass(frozen=True)
class Bound:
    """A closed interval ``[lo, hi]`` a setting must lie in (``inf_ok``: ``inf`` is also allowed).

    Parameters
    ----------
    lo, hi : float
        The smallest and the largest allowed value.
    what : str
        What the setting is (for the README's table).
    inf_ok : bool
        ``inf`` means "no bound" for this setting and is accepted besides ``[lo, hi]``.
    """

    lo: float
    hi: float
    what: str
    inf_ok: bool = False

    def contains(self, value: float) -> bool:
        """Whether ``value`` is allowed."""
        if self.inf_ok and value == math.inf:
            return True
        return self.lo <= value <= self.hi

    def describe(self) -> str:
        """``"in [1e-06, 1e+06]"`` (with ``" or inf"`` when ``inf`` is allowed)."""
        text = f"in [{_fmt(self.lo)}, {_fmt(self.hi)}]"
        return text + (" or inf" if self.inf_ok else "")


def _fmt(value: float) -> str:
    if float(value).is_integer() and abs(value) < 1e5:
        return str(int(value))
    return f"{value:g}"


#: The bound of every kind of number in a scenario file (see the README, "Limits of inputs").
BOUNDS: dict[str, Bound] = {
    "coordinate": Bound(-1e6, 1e6, "positions in m: nodes, start, waypoints, prior and goal"),
    "speed": Bound(-1e6, 1e6, "velocities in m/s: start and prior mean"),
    "input": Bound(-1e6, 1e6, "inputs: schedule u, random mean"),
    "sigma": Bound(1e-6, 1e6, "network.sigma (range noise std, m)"),
    "rii": Bound(0.0, 1e12, "network.rii (range information per node)"),
    "dt": Bound(1e-6, 1e3, "dynamics.dt (s)"),
    "q": Bound(-1e6, 1e6, "dynamics.q entries (m^2)"),
    "gain": Bound(0.0, 1e3, "nominal.gain, nominal.damping"),
    "u_max": Bound(1e-6, 1e6, "nominal.u_max"),
    "std": Bound(
        0.0,
        1e6,
        "standard deviations: prior_std, unknown_input_std, roughening, self_localization_std",
    ),
    "variance": Bound(0.0, 1e12, "random.variance"),
    "fraction": Bound(0.0, 1.0, "adversary.ess_threshold"),
    "alpha": Bound(0.0, 1e6, "controller.alpha, --alphas"),
    "d_max": Bound(0.0, 1e6, "controller.d_max, --horizon-d-max", inf_ok=True),
    "option_bound": Bound(0.0, 1e6, "options speed_max, terminal_radius", inf_ok=True),
    "arrive_within": Bound(1e-6, 1e6, "mission.arrive_within (m)", inf_ok=True),
    "correction": Bound(0.0, 1e6, "mission.correction_max"),
    "tol": Bound(0.0, 1.0, "options tol"),
    "steps": Bound(1, 100_000, "steps"),
    "step": Bound(0, 100_000, "nominal schedule start, arrive_by"),
    "runs": Bound(1, 10**9, "monte_carlo.runs, --runs (memory is checked too)"),
    "particles": Bound(1, 10**9, "adversary.particles, --particles (memory is checked too)"),
    "seed": Bound(0, 10**18, "monte_carlo.seed, --seed"),
    "workers": Bound(1, 1024, "--workers"),
    "iterations": Bound(1, 100_000, "options horizon, samples, max_iter, max_rounds"),
    "position_std": Bound(0.0, 1e4, "network position_std, node position_std (m)"),
    "node_draws": Bound(1, 4096, "controller.node_draws"),
    "worst_power": Bound(1.0, 1024.0, "controller.worst_power"),
    "deviation": Bound(0.0, 1e6, "locsec bound --deviations, --arrive-within (m)"),
}


# -- memory ------------------------------------------------------------------------------------
_override: float | None = None

#: Bytes per particle of a chunk while the filter runs (state, weights and temporaries).
PARTICLE_BYTES = 160
#: Bytes per run and step of a stored rollout (states, estimates, inputs, det J) and of a
#: chunk's pre-drawn noise, without the per-node measurement noise.
RUN_STEP_BYTES = 8 * (4 + 4 + 2 + 2 + 1 + 4 + 4) + 1
#: Bytes per block of 10 runs and step for the filter's random generators.
GENERATOR_BYTES = 1500
#: Bytes of one resolved sweep point (the validated scenario, its values and its job).
SWEEP_POINT_BYTES = 20_000
#: Seconds of Python work per time step of one chunk of runs, whatever its particles (the
#: streams, the bookkeeping, a Taylor decision; an optimising controller takes longer): `locsec
#: run` of the letter scenario at 3000 steps, 2 runs and 1 particle took 4.2 s for its
#: 3 x 3000 chunk-steps (0.46 ms each) on the 2-core development machine.
STEP_SECONDS = 5e-4
#: Memory of the interpreter with numpy and locsec imported.
BASE_BYTES = 150 * 2**20


def machine_memory() -> int:
    """The machine's memory in bytes (the cgroup limit when it is lower), or 8 GiB if unknown."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 * 2**30
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as fh:
            text = fh.read().strip()
        if text.isdigit():
            total = min(total, int(text))
    except OSError:
        pass
    return int(total)


def set_memory_limit(gib: float | None) -> None:
    """Set the memory limit (GiB) that :func:`memory_limit` returns; ``None``: the default."""
    global _override
    _override = None if gib is None else float(gib)


def memory_limit() -> int:
    """The limit in bytes: the value set with :func:`set_memory_limit`, else 80 % of the machine."""
    if _override is not None:
        return int(_override * 2**30)
    return int(0.8 * machine_memory())


@dataclass(frozen=True)
class Estimate:
    """Estimated peak memory (bytes) and work (particle-steps) of a request.

    Parameters
    ----------
    memory : int
        Peak resident memory in bytes.
    particle_steps : int
        Particle updates of the adversary's filter (about 1e7 per second and core).
    what : str
        What was estimated, for messages.
    step_seconds : float
        Time that does not scale with the particles: the Python work of each time step of each
        chunk of runs (controller, streams, bookkeeping), which dominates with few particles.
    """

    memory: int
    particle_steps: int
    what: str
    step_seconds: float = 0.0

    def describe(self) -> str:
        """``"about 1.2 GiB and 3.4e+09 particle-steps (~6 min)"`` (memory alone without work)."""
        if self.particle_steps == 0 and self.step_seconds == 0:
            return f"about {_gib(self.memory)}"
        seconds = self.particle_steps / 1e7 + self.step_seconds
        work = f"{self.particle_steps:.2g} particle-steps (~{_duration(seconds)})"
        return f"about {_gib(self.memory)} and {work}"


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**28 else f"{n / 2**20:.3g} MiB"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.0f} h"
    return f"{seconds / 86400:.3g} days"


def estimate_rollouts(
    rollouts: int,
    runs: int,
    steps: int,
    particles: int,
    nodes: int,
    workers: int | None = None,
    what: str = "this run",
) -> Estimate:
    """Memory and work of ``rollouts`` Monte Carlo rollouts kept in memory together.

    Parameters
    ----------
    rollouts : int
        Rollouts whose arrays are stored at the end (an experiment keeps all of them).
    runs, steps, particles, nodes : int
        ``R``, ``T``, ``N`` and ``S``.
    workers : int, optional
        Chunks simulated at the same time (default: the machine's cores).
    what : str
        What is estimated, for messages.

    Returns
    -------
    Estimate
    """
    from locsec.simulate import RUN_BLOCK, default_chunk_runs

    runs, steps, particles, nodes = int(runs), int(steps), int(particles), int(nodes)
    chunk = min(runs, default_chunk_runs(runs, particles))
    chunks = max(1, math.ceil(runs / max(1, chunk)))
    workers = max(1, min(chunks, workers or os.cpu_count() or 1))
    blocks = math.ceil(chunk / RUN_BLOCK)
    per_chunk = (
        chunk * particles * PARTICLE_BYTES
        + chunk * steps * (RUN_STEP_BYTES + 8 * nodes)
        + blocks * (steps + 1) * GENERATOR_BYTES
    )
    stored = rollouts * runs * (steps + 1) * RUN_STEP_BYTES
    memory = BASE_BYTES + stored + workers * per_chunk
    overhead = rollouts * steps * chunks * STEP_SECONDS  # Python work: one thread (the GIL)
    return Estimate(memory, rollouts * runs * steps * particles, what, overhead)


def estimate_sweep_points(points: int) -> Estimate:
    """Memory of resolving ``points`` sweep points (before any runs)."""
    return Estimate(BASE_BYTES + points * SWEEP_POINT_BYTES, 0, f"{points} sweep points")


def check_memory(estimate: Estimate, option: str = "--max-memory") -> Estimate:
    """Raise :class:`LocsecError` if ``estimate`` needs more memory than :func:`memory_limit`.

    Parameters
    ----------
    estimate : Estimate
    option : str
        The option that raises the limit, named in the message (``--max-memory``, followed
        by ``GIB``; or a call such as ``locsec.limits.set_memory_limit(gib)``, as it is).
    """
    limit = memory_limit()
    if estimate.memory > limit:
        raise LocsecError(
            f"{estimate.what} needs {estimate.describe()}, more than the memory limit "
            f"{_gib(limit)}; use fewer runs, steps or particles (or raise the limit with "
            f"{option if '(' in option else option + ' GIB'})"
        )
    return estimate


def readme_table() -> str:
    """The README's "Limits of inputs" table (a test checks that the README has it verbatim)."""
    rows = ["| input | allowed |", "| --- | --- |"]
    for bound in BOUNDS.values():
        rows.append(f"| {bound.what} | {bound.describe()} |")
    rows.append(f"| a scenario or sweep file | a regular file of at most {MAX_FILE_BYTES} bytes |")
    rows.append(f"| nesting of TOML tables and arrays | at most {MAX_TOML_DEPTH} levels |")
    rows.append(f"| points of a sweep | at most {MAX_SWEEP_POINTS} |")
    return "\n".join(rows)


def count_points(grid_sizes: Sequence[int]) -> int:
    """Points of a grid (the product of its sizes) without building them."""
    return math.prod(int(n) for n in grid_sizes)
