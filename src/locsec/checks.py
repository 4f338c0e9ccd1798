"""The constraint vocabulary: the bounds of every input and the argument checks of the public
numerical functions (positions, node layouts, RIIs, scalars).

Bounds of inputs
----------------
Every number of a scenario (and every CLI option that overrides one) is checked against a bound
at the boundary, chosen so that the whole computation stays within the range of double-precision
floats (about 1e308) whatever values inside the bounds are combined:

- with ``sigma >= 1e-6`` the Fisher weights are ``lambda = 1/sigma^2 <= 1e12``; ``det J`` is at most
  ``(S lambda)^2`` and its gradient, with a node counted as coinciding within 1e-12 times the
  layout's scale (:mod:`locsec.core.fisher`; at least 1e-12 m for layouts of at least 1 m), at most
  about ``S^2 lambda^2 / 1e-12`` per metre of scale: below 1e50 for the ~5e4 nodes a 1 MiB file
  can hold;
- ``alpha <= 1e6`` keeps the secrecy change below about 1e56 m, so that positions stay below
  about ``steps^2 dt`` times that (< 1e73 m) and squared distances, log-likelihoods
  (``d^2 / sigma^2``) and quadratic costs below 1e170;
- coordinates, speeds, inputs and standard deviations of at most 1e6 (variances 1e12) are far
  inside that range too, and ``dt`` in [1e-6, 1e3] and ``steps <= 1e5`` bound the growth of a
  position by the dynamics (2).

The bounds are a contract, not an estimate: a results file is written only when every number in
it is finite (:func:`locsec.store.check_finite`), so a combination that still overflows
stops with an error instead of a file with NaN in it.

Argument checks
---------------

Every check raises :class:`~locsec.errors.ValidationError` (a ``ValueError``) whose message names
the argument, and the entry when one entry is at fault (``"nodes[2][1] = nan: ..."``). The checks
are strict, as at the scenario boundary: no booleans, strings, ``None`` or other objects stand in
for numbers. They are cheap: one conversion and one or two reductions per array, no Python loop
over the entries (the loops below run only to word the error once a check has failed).

Documented ranges
-----------------
coordinates
    finite, ``|x| <= COORD_MAX`` (1e300 m), so that differences of coordinates are finite.
range information intensities
    finite, ``>= 0``, summing to at most ``RII_SUM_MAX`` (1e120): then ``det J <= (sum)^2 / 4``
    and every intermediate sum of :mod:`locsec.core.fisher` (at most ``~1e24 (sum)^2`` in the scaled
    units it computes in) is finite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import ValidationError

__all__ = [
    "BOUNDS",
    "COORD_MAX",
    "MAX_FILE_BYTES",
    "MAX_SWEEP_POINTS",
    "MAX_TOML_DEPTH",
    "NODE_BOUNDS",
    "RII_SUM_MAX",
    "Bound",
    "as_array",
    "as_nodes",
    "as_nonneg_scalar",
    "as_points",
    "as_rii",
    "check_coordinate",
    "check_rii_value",
    "count_points",
    "readme_table",
    "require_positive_integer",
    "require_within",
]

FloatArray = NDArray[np.float64]

#: Largest accepted coordinate magnitude (m): differences of two coordinates stay finite.
COORD_MAX = 1e300
#: Largest accepted sum of the RIIs: ``det J <= RII_SUM_MAX**2 / 4`` and the scaled gradient and
#: Hessian sums of :mod:`locsec.core.fisher` stay below ~1e265.
RII_SUM_MAX = 1e120

_NUMERIC_KINDS = "fiu"  # float, signed and unsigned integer dtypes
_REAL_TYPES = (int, float, np.integer, np.floating)
_F64 = np.dtype(np.float64)


def _first_bad(arr: NDArray[Any], bad: NDArray[np.bool_]) -> tuple[str, Any]:
    """Index suffix ``"[i][j]"`` and value of the first True entry of ``bad``."""
    where = tuple(int(i) for i in np.argwhere(bad)[0])
    return "".join(f"[{i}]" for i in where), arr[where].item()


def as_array(name: str, value: object) -> FloatArray:
    """``value`` as a float array, refusing anything that is not a (nested) sequence of numbers.

    Booleans, strings, ``None``, complex numbers and ragged nesting raise
    :class:`~locsec.errors.ValidationError` naming ``name`` (NumPy would turn ``"1.5"`` into 1.5
    and ``None`` into NaN).
    """
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ValidationError(name, value, "must be a rectangular array of numbers") from exc
    if not isinstance(value, np.ndarray) and arr.dtype.kind in _NUMERIC_KINDS and arr.ndim:
        # Nested lists: NumPy turns True into 1.0; look at the element types (a C-level scan).
        kinds = set(map(type, np.asarray(value, dtype=object).flat))
        if bool in kinds or np.bool_ in kinds:
            raise ValidationError(name, value, "must be numbers, not booleans")
    if arr.dtype is _F64:
        return arr
    kind = arr.dtype.kind
    if kind in _NUMERIC_KINDS:
        return arr.astype(np.float64)
    if kind == "O":
        flat = arr.ravel()
        for i, item in enumerate(flat):
            if isinstance(item, bool) or not isinstance(
                item, (int, float, np.integer, np.floating)
            ):
                index = (
                    "".join(f"[{k}]" for k in np.unravel_index(i, arr.shape)) if arr.ndim else ""
                )
                raise ValidationError(f"{name}{index}", item, "must be a number")
        return arr.astype(np.float64)
    what = {"b": "booleans", "U": "strings", "S": "strings", "c": "complex numbers"}.get(
        kind, f"{arr.dtype} values"
    )
    raise ValidationError(name, value, f"must be numbers, not {what}")


def _check_range(name: str, arr: FloatArray, low: float, high: float, reason: str) -> None:
    """Raise naming the first entry outside ``[low, high]`` or not finite (one reduction each)."""
    if arr.size and not (arr.min() >= low and arr.max() <= high):  # False for NaN too
        bad = ~((arr >= low) & (arr <= high))
        index, item = _first_bad(arr, bad)
        why = "must be a finite number" if not math.isfinite(item) else reason
        raise ValidationError(f"{name}{index}", item, why)


def as_points(
    name: str, value: object, last_dim: int = 2, *, ndim: int | None = None
) -> FloatArray:
    """Finite coordinates of shape ``(..., last_dim)`` (or exactly ``ndim`` axes) as floats.

    Parameters
    ----------
    name : str
        The argument's name, used in the error message.
    value : array_like
    last_dim : int
        Required length of the last axis.
    ndim : int, optional
        Required number of axes (e.g. 2 for a node layout ``(S, 2)``).

    Returns
    -------
    ndarray of float64
        ``value`` itself when it is already a float64 array.

    Raises
    ------
    ValidationError
        Not numbers, wrong shape, or an entry NaN, infinite or beyond ``COORD_MAX``.
    """
    arr = as_array(name, value)
    if arr.shape[-1:] != (last_dim,) or (ndim is not None and arr.ndim != ndim):
        want = f"({', '.join(['S'] * (ndim - 1))}, {last_dim})" if ndim else f"(..., {last_dim})"
        raise ValidationError(name, value, f"must have shape {want}, got {arr.shape}")
    _check_range(name, arr, -COORD_MAX, COORD_MAX, f"must be within +-{COORD_MAX:g}")
    return arr


def as_nodes(name: str, value: object) -> FloatArray:
    """A node layout: finite coordinates of shape ``(S, 2)`` (see :func:`as_points`)."""
    return as_points(name, value, 2, ndim=2)


def as_rii(name: str, value: object, n_nodes: int) -> float | FloatArray:
    """Range information intensities: one number, or one per node (shape ``(S,)``).

    Each must be finite and ``>= 0`` and their sum at most ``RII_SUM_MAX`` (1e120), so that
    ``det J <= (sum)^2 / 4`` and the derivatives' intermediate sums are finite. Returns a float
    for a scalar, else a float array.
    """
    if isinstance(value, (float, int)) and not isinstance(value, bool):
        try:
            lam = float(value)
        except OverflowError as exc:  # an int beyond the float range
            raise ValidationError(name, value, "must be finite") from exc
        check_rii_value(name, lam, n_nodes)
        return lam
    arr = as_array(name, value)
    if arr.ndim == 0:
        check_rii_value(name, float(arr), n_nodes)
        return float(arr)
    if arr.shape != (n_nodes,):
        raise ValidationError(
            name, value, f"must be one number or one per node, shape ({n_nodes},); got {arr.shape}"
        )
    _check_range(name, arr, 0.0, RII_SUM_MAX, "must be >= 0")
    total = float(arr.sum())
    if total > RII_SUM_MAX:
        raise ValidationError(name, value, f"sums to {total:.3g}, more than {RII_SUM_MAX:g}")
    return arr


def check_rii_value(name: str, lam: float, n_nodes: int) -> None:
    """Check one RII shared by ``n_nodes`` nodes (see :func:`as_rii`)."""
    if not math.isfinite(lam):
        raise ValidationError(name, lam, "must be a finite number")
    if lam < 0:
        raise ValidationError(name, lam, "must be >= 0")
    if lam * n_nodes > RII_SUM_MAX:
        raise ValidationError(
            name,
            lam,
            f"times {n_nodes} nodes sums to {lam * n_nodes:.3g}, more than {RII_SUM_MAX:g}",
        )


def check_coordinate(name: str, x: float) -> None:
    """Raise unless the float ``x`` is a finite coordinate within ``COORD_MAX``."""
    if not -COORD_MAX <= x <= COORD_MAX:
        why = (
            "must be a finite number" if not math.isfinite(x) else f"must be within +-{COORD_MAX:g}"
        )
        raise ValidationError(name, x, why)


def as_nonneg_scalar(name: str, value: object, *, allow_inf: bool = False) -> float:
    """A real number ``>= 0`` (``inf`` only if ``allow_inf``), as a float; no booleans.

    Raises
    ------
    ValidationError
        Naming ``name`` for a boolean, a non-number, NaN, a negative value or a refused ``inf``.
    """
    if isinstance(value, bool) or not isinstance(value, _REAL_TYPES):
        if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu":
            value = value.item()
        else:
            raise ValidationError(name, value, "must be a real number")
    try:
        x = float(value)
    except OverflowError as exc:  # an int beyond the float range
        raise ValidationError(name, value, "must be finite") from exc
    if x >= 0.0 and (x < math.inf or allow_inf):
        return x
    if math.isnan(x):
        raise ValidationError(name, x, "must be a number, not NaN")
    if x < 0.0:
        raise ValidationError(name, x, "must be >= 0")
    raise ValidationError(name, x, "must be finite")


def require_bool(name: str, value: object) -> None:
    """Raise :class:`ValidationError` unless ``value`` is ``True`` or ``False`` (a string such as
    ``"no"`` is truthy: taken as a flag it would mean yes)."""
    if not isinstance(value, bool | np.bool_):
        raise ValidationError(name, value, "must be True or False")


def require_positive_integer(name: str, value: object) -> None:
    """Raise :class:`ValidationError` unless ``value`` is an integer ``>= 1`` (not a boolean)."""
    require_integer(name, value, 1)


def require_integer(name: str, value: object, low: int = 0, optional: bool = False) -> None:
    """Raise :class:`ValidationError` unless ``value`` is an integer ``>= low`` (not a boolean,
    not a float; ``None`` too where ``optional``: "the default", never 0 for it)."""
    if optional and value is None:
        return
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < low:
        kind = {0: "a non-negative integer", 1: "a positive integer"}.get(
            low, f"an integer >= {low}"
        )
        raise ValidationError(name, value, f"must be {kind}" + (" or None" if optional else ""))


# -- bounds of inputs ---------------------------------------------------------------------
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
    #: ``lo`` itself is not allowed (``(lo, hi]``).
    open_lo: bool = False

    def contains(self, value: float) -> bool:
        """Whether ``value`` is allowed."""
        if self.inf_ok and value == math.inf:
            return True
        return (self.lo < value if self.open_lo else self.lo <= value) and value <= self.hi

    def describe(self) -> str:
        """``"in [1e-06, 1e+06]"`` (with ``" or inf"`` when ``inf`` is allowed)."""
        text = f"in {'(' if self.open_lo else '['}{_fmt(self.lo)}, {_fmt(self.hi)}]"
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
    "sides": Bound(3, 1024, "safety.sides (locsec.models.safety.MAX_SIDES)"),
    "position_std": Bound(0.0, 1e4, "network position_std, node position_std (m)"),
    "node_draws": Bound(1, 4096, "controller.node_draws"),
    "worst_power": Bound(1.0, 1024.0, "controller.worst_power"),
    "deviation": Bound(0.0, 1e6, "locsec bound --deviations, --arrive-within (m)"),
}


#: The bound of each parameter of a node table's node (``[[network.node]]``), by its kind: the
#: one the file is checked against and its message quotes (within the sensor model's own range,
#: :mod:`locsec.core.sensing`).
NODE_BOUNDS: dict[str, dict[str, Bound]] = {
    "range": {
        "sigma": Bound(1e-9, 1e6, "range node sigma (m, at d0)"),
        "exponent": Bound(0.0, 8.0, "range node exponent"),
        "d0": Bound(1e-9, 1e6, "range node d0 (m)"),
    },
    "bearing": {"sigma": Bound(1e-9, 1.0, "bearing node sigma (rad)")},
    "rss": {
        "sigma_db": Bound(1e-6, 100.0, "RSS node sigma_db (dB)"),
        "exponent": Bound(0.0, 10.0, "RSS node exponent (path loss)", open_lo=True),
        "p0_dbm": Bound(-300.0, 300.0, "RSS node p0_dbm (dBm)"),
        "d0": Bound(1e-9, 1e6, "RSS node d0 (m)"),
    },
    "tdoa": {"sigma": Bound(1e-9, 1e6, "TDOA node sigma (m)")},
}


def require_within(name: str, value: float, kind: str) -> None:
    """Raise :class:`ValidationError` naming ``name`` unless ``value`` (a number, already
    type-checked) is within ``BOUNDS[kind]``: the same bound as the file's and the CLI's."""
    bound = BOUNDS[kind]
    if not bound.contains(value):
        raise ValidationError(name, value, f"must be {bound.describe()}")


def readme_table() -> str:
    """The README's "Limits of inputs" table (a test checks that the README has it verbatim)."""
    rows = ["| input | allowed |", "| --- | --- |"]
    for bound in (*BOUNDS.values(), *(b for kind in NODE_BOUNDS.values() for b in kind.values())):
        rows.append(f"| {bound.what} | {bound.describe()} |")
    rows.append(f"| a scenario or sweep file | a regular file of at most {MAX_FILE_BYTES} bytes |")
    rows.append(f"| nesting of TOML tables and arrays | at most {MAX_TOML_DEPTH} levels |")
    rows.append(f"| points of a sweep | at most {MAX_SWEEP_POINTS} |")
    return "\n".join(rows)


def count_points(grid_sizes: Sequence[int]) -> int:
    """Points of a grid (the product of its sizes) without building them."""
    return math.prod(int(n) for n in grid_sizes)
