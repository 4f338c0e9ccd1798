"""The ``locsec`` command: a thin layer over :mod:`locsec.studies`.

User errors (bad files, bad options) are printed on one line to stderr with exit code 2; a
traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import os
import signal
import sys
import warnings

#: Exit codes of an interrupted command: 128 + the signal (SIGINT 130, SIGTERM 143).
INTERRUPTED = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _interrupted_while_starting(signum: int, frame: object) -> None:
    """Ctrl-C or SIGTERM while the command is still importing: one line, no traceback."""
    os.write(2, b"locsec: interrupted\n")
    os._exit(INTERRUPTED.get(signum, 128 + signum))


def _started_as_program() -> bool:
    main_module = sys.modules.get("__main__")
    spec = getattr(main_module, "__spec__", None)
    script = os.path.basename(getattr(main_module, "__file__", None) or "")
    return (spec is not None and spec.name == "locsec.__main__") or script == "locsec"


if _started_as_program():  # the heavy imports below take a noticeable fraction of a second
    for _sig in INTERRUPTED:
        signal.signal(_sig, _interrupted_while_starting)

# Imported after the handler above is in place (E402).
import argparse  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import stat  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from locsec import __version__  # noqa: E402
from locsec.errors import LocsecError  # noqa: E402

__all__ = ["main"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad options as a LocsecError (one line, exit 2), and takes options
    only as spelled in full (an abbreviation such as ``--objective`` for ``--objectives`` is
    an unknown option, not silently another one)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        # argparse writes "argument --runs: <the type's message>"; the type's messages already
        # start with the option ("--runs = 'x': ..."), so the prefix would say it twice.
        match = re.match(r"argument (\S+?)(?:/\S+)?: (.*)$", message, re.S)
        if match and match.group(2).startswith(match.group(1).split("/")[0]):
            message = match.group(2)
        command = self.prog.removeprefix("locsec").strip()
        raise LocsecError(f"{command}: {message}" if command else message)


def _bounded_int(name: str, kind: str) -> Any:
    """An option type: an integer within ``checks.BOUNDS[kind]`` (no floats, no 10**400)."""

    def parse(text: str) -> int:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        cleaned = text.strip().replace("_", "")
        if not re.fullmatch(r"[+-]?\d{1,30}", cleaned):
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be an integer {bound.describe()}"
            )
        value = int(cleaned)
        if not bound.contains(value):
            raise argparse.ArgumentTypeError(f"--{name} = {value}: must be {bound.describe()}")
        return value

    return parse


def _positive_int(name: str) -> Any:
    kinds = {"runs": "runs", "particles": "particles", "workers": "workers"}
    return _bounded_int(name, kinds.get(name, "iterations"))


_seed = _bounded_int("seed", "seed")


def _number_list(name: str, kind: str, integer: bool = False) -> Any:
    """An option type: comma-separated numbers, each within ``checks.BOUNDS[kind]``."""

    def parse(text: str) -> list[Any]:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        parts = text.split(",")
        if len(parts) > 1000:
            raise argparse.ArgumentTypeError(f"--{name}: at most 1000 values, not {len(parts)}")
        values = []
        for k, part in enumerate(parts):
            word = part.strip()
            try:
                value: float = int(word) if integer else float(word)
            except ValueError:
                what = "an integer" if integer else "a number"
                raise argparse.ArgumentTypeError(
                    f"--{name}[{k}] = {part[:40]!r}: not {what}"
                ) from None
            if math.isnan(value) or not bound.contains(value):
                raise argparse.ArgumentTypeError(
                    f"--{name}[{k}] = {part[:40]!r}: must be {bound.describe()}"
                )
            values.append(value)
        return values

    return parse


_alphas = _number_list("alphas", "alpha")
_horizon_alphas = _number_list("horizon-alphas", "alpha")
_horizons = _number_list("horizons", "iterations", integer=True)
_posterior_alphas = _number_list("posterior-alphas", "alpha")
_deviations = _number_list("deviations", "deviation")


def _one_number(name: str, kind: str) -> Any:
    """An option type: one number within ``checks.BOUNDS[kind]``."""

    def parse(text: str) -> float:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} = {text[:40]!r}: not a number") from None
        if math.isnan(value) or not bound.contains(value):
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be {bound.describe()}"
            )
        return value

    return parse


_arrive_within = _one_number("arrive-within", "deviation")


def _choices(option: str, known: Sequence[str]) -> Any:
    """An option type: comma-separated names, each one of ``known``."""

    def parse(text: str) -> list[str]:
        names = [part.strip() for part in text.split(",")]
        for k, name in enumerate(names):
            if name not in known:
                raise argparse.ArgumentTypeError(
                    f"--{option}[{k}] = {name[:40]!r}: must be one of {', '.join(known)}"
                )
        return list(dict.fromkeys(names))

    return parse


def _d_maxes(text: str) -> list[float]:
    values = _number_list("horizon-d-max", "d_max")(text)
    for k, value in enumerate(values):
        if value <= 0:
            raise argparse.ArgumentTypeError(f"--horizon-d-max[{k}] = {value!r}: must be > 0")
    return values


def _alpha(text: str) -> float:
    """``--alpha A``: one number within ``checks.BOUNDS["alpha"]``."""
    from locsec.checks import BOUNDS

    bound = BOUNDS["alpha"]
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--alpha = {text[:40]!r}: not a number") from None
    if math.isnan(value) or not bound.contains(value):
        raise argparse.ArgumentTypeError(f"--alpha = {text[:40]!r}: must be {bound.describe()}")
    return value


def _int_in(name: str, low: int, high: int) -> Any:
    """An option type: an integer in ``[low, high]``."""

    def parse(text: str) -> int:
        cleaned = text.strip().replace("_", "")
        if not re.fullmatch(r"[+-]?\d{1,30}", cleaned) or not low <= int(cleaned) <= high:
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be an integer in [{low}, {high}]"
            )
        return int(cleaned)

    return parse


def _names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise argparse.ArgumentTypeError("--controllers: give at least one name")
    return names


def _memory(text: str) -> float:
    """``--max-memory GIB``: a positive number of GiB."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--max-memory = {text[:40]!r}: must be a number of GiB"
        ) from None
    if not 0 < value <= 2**20:
        raise argparse.ArgumentTypeError(f"--max-memory = {text[:40]!r}: must be in (0, 1048576]")
    return value


_HOST = re.compile(
    r"(?:[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}"
    r"[A-Za-z0-9])?)*|\[[0-9A-Fa-f:.]+\])"
)


def _scheduler(text: str) -> str:
    """``--scheduler``: ``local``, ``[tcp|tls|ws|wss]://host:port``, ``host:port``, or an
    existing scheduler file (JSON) -- checked before anything connects."""
    if text == "local":
        return text
    if os.path.isfile(text):
        _scheduler_file(text)
        return text
    match = re.fullmatch(r"(?:(tcp|tls|ws|wss)://)?(.+):(\d{1,5})/?", text)
    if match and _HOST.fullmatch(match.group(2)) and 1 <= int(match.group(3)) <= 65535:
        return text
    raise argparse.ArgumentTypeError(
        f"--scheduler = {text[:80]!r}: must be 'local', host:port, tcp://host:port "
        "(port 1-65535) or an existing scheduler file"
    )


def _scheduler_file(path: str) -> None:
    """A Dask scheduler file: JSON (at most 1 MiB) whose ``address`` is a string."""
    import json

    bad = f"--scheduler = {path[:80]!r}: not a Dask scheduler file"
    try:
        with open(path, "rb") as fh:
            data = json.loads(fh.read(1 << 20).decode("utf-8"))
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{bad} (cannot read it: {exc.strerror or exc})") from None
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise argparse.ArgumentTypeError(f"{bad} (not JSON)") from None
    address = data.get("address") if isinstance(data, dict) else None
    if not isinstance(address, str) or not address.strip():
        raise argparse.ArgumentTypeError(f'{bad} (no "address" string in it)')


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="locsec",
        description="Location secrecy by trajectory control (reproduce the letter, run scenarios).",
    )
    parser.add_argument("--version", action="version", version=f"locsec {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    # --debug is accepted after the command too (default SUPPRESS: it never resets the flag).
    common = _Parser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks for errors"
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add_parser = sub.add_parser

    def sub_parser(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        return add_parser(name, parents=[common], **kwargs)

    sub.add_parser = sub_parser  # type: ignore[method-assign]

    def memory_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--max-memory",
            type=_memory,
            default=None,
            metavar="GIB",
            help="refuse work estimated to need more memory than this (default: 80%% of the "
            "machine's memory)",
        )

    def mc_options(p: argparse.ArgumentParser, runs_default: int | None) -> None:
        p.add_argument(
            "--runs",
            type=_positive_int("runs"),
            default=runs_default,
            help="Monte Carlo runs"
            + (f" (default {runs_default})" if runs_default else " (default: the scenario's)"),
        )
        p.add_argument(
            "--seed",
            type=_seed,
            default=0 if runs_default else None,
            help="root random seed (default 0)"
            if runs_default
            else "root random seed (default: the scenario's)",
        )
        p.add_argument(
            "--particles",
            type=_positive_int("particles"),
            default=None,
            help="adversary particles per run (default: the scenario's)",
        )
        p.add_argument(
            "--kernel",
            choices=("auto", "numpy", "numba"),
            default=None,
            help="adversary filter kernel (numba: the 'fast' extra, compiled, both filters; auto: "
            "numba where installed; default: the scenario's, auto)",
        )
        p.add_argument(
            "--filter",
            choices=("bootstrap", "rbpf"),
            default=None,
            help="adversary particle filter: rbpf (Rao-Blackwellised) or bootstrap (default: "
            "the scenario's)",
        )
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.add_argument("--no-figures", action="store_true", help="write the data only")
        p.add_argument(
            "--format",
            choices=("csv", "netcdf"),
            default="csv",
            help="csv: the tables (default); netcdf: also results.nc, every rollout labelled "
            "(the 'xarray' extra)",
        )
        memory_option(p)

    rep = sub.add_parser("reproduce", help="regenerate the letter's Figs. 2 and 3")
    rep.add_argument("--out", default="results/letter", help="output folder (default %(default)s)")
    mc_options(rep, 100)

    run = sub.add_parser("run", help="run one scenario file (or 'letter')")
    run.add_argument("scenario", help="scenario TOML file, or 'letter' for the built-in one")
    run.add_argument("--out", default=None, help="output folder (default results/<name>)")
    run.add_argument(
        "--alphas",
        type=_alphas,
        default=None,
        help="comma-separated alphas for the psi/chi trade-off (Fig. 3)",
    )
    mc_options(run, None)

    cmp = sub.add_parser("compare", help="every controller over an alpha grid (Pareto figure)")
    cmp.add_argument(
        "scenario", nargs="?", default="letter", help="scenario TOML file, or 'letter' (default)"
    )
    cmp.add_argument(
        "--controllers",
        type=_names,
        default=None,
        help="comma-separated controllers (default taylor,exact,horizon,expected)",
    )
    cmp.add_argument(
        "--alphas",
        type=_alphas,
        default=None,
        help="comma-separated alphas (default 0.1,0.2,0.3,0.5,1,2,3,4,5)",
    )
    cmp.add_argument(
        "--horizons",
        type=_horizons,
        default=None,
        help="comma-separated horizons of the horizon controller (default 5,10)",
    )
    cmp.add_argument(
        "--horizon-d-max",
        type=_d_maxes,
        default=None,
        help="comma-separated box bounds D tried for the horizon controller (default inf,0.5,0.3)",
    )
    cmp.add_argument(
        "--horizon-alphas",
        type=_horizon_alphas,
        default=None,
        help="extra alphas of the horizon controller (default 0.005,0.01,0.02,0.05)",
    )
    cmp.add_argument(
        "--objectives",
        type=_choices("objectives", ("det_j", "posterior")),
        default=None,
        help="comma-separated secrecy objectives: det_j (the letter's, default), posterior "
        "(the predicted posterior bound; exact and horizon controllers)",
    )
    cmp.add_argument(
        "--posterior-alphas",
        type=_posterior_alphas,
        default=None,
        help="alphas of the posterior objective (default 10,30,100,300)",
    )
    cmp.add_argument(
        "--adversaries",
        type=_choices(
            "adversaries", ("applied", "nominal", "none", "smoother", "rbpf", "bootstrap")
        ),
        default=None,
        help="comma-separated adversaries that watch every run: applied, nominal, none (input "
        "knowledge), smoother (applied, RTS-smoothed after the mission), rbpf "
        "(Rao-Blackwellised), bootstrap (the bootstrap filter); default: the scenario's own",
    )
    cmp.add_argument("--out", default=None, help="output folder (default results/compare-<name>)")
    mc_options(cmp, None)

    swp = sub.add_parser("sweep", help="run a sweep file (grid of settings), resumable")
    swp.add_argument("sweep", help="sweep TOML file")
    swp.add_argument("--out", default=None, help="output folder (default results/sweep-<name>)")
    swp.add_argument(
        "--workers", type=_positive_int("workers"), default=1, help="local processes (default 1)"
    )
    swp.add_argument(
        "--scheduler",
        type=_scheduler,
        default=None,
        help="Dask scheduler address, or 'local' to start a LocalCluster",
    )
    swp.add_argument("--no-progress", action="store_true", help="no progress bar")
    memory_option(swp)

    bnd = sub.add_parser(
        "bound",
        help="the open-loop optimum of the adversary's posterior bound at each per-run "
        "deviation budget (the frontier)",
    )
    bnd.add_argument("scenario", help="scenario TOML file, or 'letter' for the built-in one")
    bnd.add_argument(
        "--deviations",
        type=_deviations,
        default=None,
        help="comma-separated per-run deviation budgets in m (default "
        "0,2.5,5,6.5,10,16,20,25,30,40,61)",
    )
    bnd.add_argument(
        "--arrive-within",
        type=_arrive_within,
        default=None,
        metavar="R",
        help="also solve every budget with the final position within R m of the nominal end",
    )
    bnd.add_argument(
        "--targets",
        type=_choices("targets", ("final", "mean")),
        default=None,
        help="comma-separated objectives: final (the bound at the end), mean (its mean over "
        "t = 1..T); default both",
    )
    bnd.add_argument(
        "--starts",
        type=_int_in("starts", 0, 1000),
        default=0,
        help="random starts per problem besides the structured ones (default 0)",
    )
    bnd.add_argument("--seed", type=_seed, default=0, help="seed of the random starts (default 0)")
    bnd.add_argument(
        "--ipopt",
        action="store_true",
        help="solve every problem with IPOPT from the same starts too (the 'nlp' extra)",
    )
    bnd.add_argument("--out", default=None, help="output folder (default results/bound-<name>)")
    bnd.add_argument("--no-figures", action="store_true", help="write the data only")

    val = sub.add_parser("validate", help="check a scenario file and say what is wrong")
    val.add_argument("scenario")

    def picture_options(p: argparse.ArgumentParser, resolution: int) -> None:
        p.add_argument("scenario", help="scenario TOML file, or 'letter' for the built-in one")
        p.add_argument("--controller", default=None, help="controller (default: the scenario's)")
        p.add_argument(
            "--alpha", type=_alpha, default=None, help="secrecy parameter (default: the scenario's)"
        )
        p.add_argument(
            "--seed", type=_seed, default=None, help="root random seed (default: the scenario's)"
        )
        p.add_argument(
            "--particles",
            type=_positive_int("particles"),
            default=None,
            help="adversary particles per run (default: the scenario's)",
        )
        p.add_argument(
            "--resolution",
            type=_int_in("resolution", 2, 2000),
            default=resolution,
            help=f"det J grid points along the longer side (default {resolution})",
        )
        memory_option(p)

    mp = sub.add_parser(
        "map", help="det J over the plane with the nodes, keep-out zones and the paths (a figure)"
    )
    picture_options(mp, 200)
    mp.add_argument("--out", required=True, help="figure file: .png, .pdf or .svg")
    mp.add_argument(
        "--runs",
        type=_positive_int("runs"),
        default=20,
        help="Monte Carlo runs of the controller's mean path (default 20)",
    )
    mp.add_argument("--no-bound", action="store_true", help="no posterior-bound (PCRB) panel")

    an = sub.add_parser(
        "animate", help="one run as a film: path, particle cloud, estimate, det J and error"
    )
    picture_options(an, 120)
    an.add_argument("--out", required=True, help="film file: .gif (Pillow) or .mp4 (ffmpeg)")
    an.add_argument(
        "--run",
        type=_int_in("run", 0, 10**9),
        default=0,
        help="which Monte Carlo run of the scenario (default 0)",
    )
    an.add_argument(
        "--fps", type=_int_in("fps", 1, 60), default=2, help="frames per second (default 2)"
    )
    return parser


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    enabled = enabled and sys.stderr is not None  # stderr closed (`2>&-`): no bar
    return tqdm(total=total, unit="run", desc=desc, disable=not enabled, leave=False)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    _check_out(args.out)  # first: a bad --out fails before the slow imports
    _check_format(args.format)
    from locsec import studies as experiments
    from locsec.config.scenario import letter_scenario
    from locsec.output import report

    _preflight(letter_scenario(), args, experiments.FIG2_ALPHAS, experiments.FIG3_ALPHAS)
    total = experiments.experiment_size(
        letter_scenario(), experiments.FIG2_ALPHAS, experiments.FIG3_ALPHAS, args.runs
    )
    with _progress_bar(total, not args.no_progress, "reproduce") as bar:
        exp = experiments.reproduce(
            args.runs,
            args.seed,
            args.particles,
            progress=bar.update,
            kernel=args.kernel,
            filter=args.filter,
        )
    written = report.write_experiment(
        exp, args.out, figures=not args.no_figures, format=args.format
    )
    _report(exp, written)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    if args.out is not None:
        _check_out(args.out)  # first: a bad --out fails before the slow imports
    from locsec import studies as experiments
    from locsec.config.scenario import load_scenario
    from locsec.output import report

    scenario = load_scenario(args.scenario)
    out = args.out or str(Path("results") / _safe_name(scenario.name))
    _check_out(out)
    _check_format(args.format)
    fig3 = args.alphas or ()
    _preflight(scenario, args, None, fig3)
    total = experiments.experiment_size(scenario, None, fig3, args.runs)
    with _progress_bar(total, not args.no_progress, scenario.name) as bar:
        exp = experiments.run_experiment(
            scenario,
            None,
            fig3,
            args.runs,
            args.seed,
            args.particles,
            progress=bar.update,
            kernel=args.kernel,
            filter=args.filter,
        )
    written = report.write_experiment(exp, out, figures=not args.no_figures, format=args.format)
    _report(exp, written)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    if args.out is not None:
        _check_out(args.out)  # first: a bad --out fails before the slow imports
    from locsec import studies as experiments
    from locsec.config.scenario import load_scenario
    from locsec.output import report

    scenario = load_scenario(args.scenario)
    controllers = args.controllers or experiments.DEFAULT_CONTROLLERS
    alphas = args.alphas or experiments.DEFAULT_ALPHAS
    horizons = args.horizons or experiments.DEFAULT_HORIZONS
    d_maxes = args.horizon_d_max or experiments.DEFAULT_HORIZON_D_MAX
    extra = (
        experiments.DEFAULT_HORIZON_ALPHAS if args.horizon_alphas is None else args.horizon_alphas
    )
    objectives = args.objectives or ("det_j",)
    adversaries = args.adversaries or (scenario.adversary.input_knowledge,)
    posterior = (
        experiments.DEFAULT_POSTERIOR_ALPHAS
        if args.posterior_alphas is None
        else args.posterior_alphas
    )
    runs = args.runs or scenario.monte_carlo.runs
    out = args.out or str(Path("results") / f"compare-{_safe_name(scenario.name)}")
    _check_out(out)
    _check_format(args.format)
    _preflight_compare(scenario, args, controllers, alphas, horizons, d_maxes)
    total = experiments.compare_size(
        controllers, alphas, horizons, runs, d_maxes, extra, objectives, posterior
    )
    with _progress_bar(total, not args.no_progress, "compare") as bar:
        cmp = experiments.compare(
            scenario,
            controllers,
            alphas,
            horizons,
            d_maxes,
            args.runs,
            args.seed,
            args.particles,
            progress=bar.update,
            kernel=args.kernel,
            filter=args.filter,
            horizon_alphas=extra,
            objectives=objectives,
            adversaries=adversaries,
            posterior_alphas=posterior,
        )
    written = report.write_comparison(cmp, out, figures=not args.no_figures, format=args.format)
    print(f"{scenario.name}: {runs} runs, {cmp.wall_seconds:.1f} s")
    print(
        f"  {'controller':24s} {'alpha':>6s} {'adversary':>9s} {'rmse_T':>7s} {'rmse':>6s} "
        f"{'sum_det_j':>9s} {'chi':>7s} {'effort':>7s} {'us':>8s} {'offset_T':>8s}"
    )
    for row in cmp.rows():
        c = dict(zip(experiments.COMPARE_COLUMNS, row, strict=True))
        label = cmp.label(c["controller"], c["horizon"], c["d_max"], c["objective"] or "det_j")
        alpha = "" if c["alpha"] is None else f"{c['alpha']:g}"
        print(
            f"  {label:24s} {alpha:>6s} {c['adversary']:>9s} {c['final_rmse']:7.3f} "
            f"{c['mean_rmse']:6.3f} {c['sum_det_j']:9.3f} {c['chi']:7.2f} "
            f"{c['effort']:7.2f} {c['decision_us']:8.1f} {c['final_offset']:8.2f}"
        )
    print(f"  wrote {len(written)} files to {Path(written[0]).parent}")
    _warn(cmp.warnings())
    return 0


def _warn(warnings: Sequence[str]) -> None:
    """Each warning on its own line of stderr (``locsec: warning: ...``)."""
    for text in warnings:
        _say(f"locsec: warning: {text}")


def _cmd_sweep(args: argparse.Namespace) -> int:
    out = args.out or str(Path("results") / f"sweep-{_safe_name(Path(args.sweep).stem)}")
    _check_out(out, replace=False)  # first (resumed in place, not replaced)
    from locsec.studies.sweep import finished_points, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    with _progress_bar(len(sweep.points), not args.no_progress, "sweep") as bar:
        bar.unit = "point"
        try:
            table, computed = run_sweep(
                sweep, out, args.workers, args.scheduler, bar.update, notice=_say
            )
        except KeyboardInterrupt:
            bar.close()
            _say(
                f"locsec: interrupted: {finished_points(out, sweep)} of {len(sweep.points)} "
                f"points are finished and kept in {out}; run the same command to resume"
            )
            return _Signals.code()
    print(
        f"{args.sweep}: {len(sweep.points)} points ({computed} computed now, "
        f"{len(sweep.points) - computed} already done); table {table}"
    )
    return 0


def _cmd_bound(args: argparse.Namespace) -> int:
    if args.out is not None:
        _check_out(args.out)  # first: a bad --out fails before the slow imports
    from locsec import studies as experiments
    from locsec.config.scenario import load_scenario
    from locsec.output import report

    scenario = load_scenario(args.scenario)
    out = args.out or str(Path("results") / f"bound-{_safe_name(scenario.name)}")
    _check_out(out)
    if args.ipopt:
        from locsec.control.nlp import casadi_module

        casadi_module()  # a missing CasADi fails now, not after the first frontier
    _Context.scenario = scenario
    result = experiments.mission_bound(
        scenario,
        experiments.DEFAULT_DEVIATIONS if args.deviations is None else args.deviations,
        arrive_within=args.arrive_within,
        targets=args.targets or experiments.TARGETS,
        starts=args.starts,
        seed=args.seed,
        ipopt=args.ipopt,
    )
    written = report.write_bound(result, scenario, out, figures=not args.no_figures)
    print(
        f"{scenario.name}: {len(result.points)} problems, {result.wall_seconds:.1f} s, "
        f"nominal bound final {result.nominal_final:.3f} m, mean {result.nominal_mean:.3f} m"
    )
    modes = [None] if result.arrive_within is None else [None, result.arrive_within]
    header = "  deviation (m)"
    for target in result.targets:
        for mode in modes:
            header += f" {target + ('' if mode is None else f' R={mode:g}'):>13s}"
    print(header)
    for d in result.deviations:
        line = f"  {d:13g}"
        for target in result.targets:
            for mode in modes:
                (p,) = [
                    q
                    for q in result.points
                    if q.target == target and q.arrive_within == mode and q.deviation == d
                ]
                line += f" {'x' + format(p.ratio, '.3f') + ('' if p.converged else '*'):>13s}"
        print(line)
    if not result.converged:
        print("  *: not converged (KKT residual above the tolerance; see bound.json)")
    if result.ipopt and result.ipopt_agreement() is not None:
        print(
            "  IPOPT from the same starts: largest relative difference "
            f"{result.ipopt_agreement():.2e}; started at these optima: "
            f"{result.ipopt_confirmation():.2e}"
        )
    print(f"  wrote {len(written)} files to {Path(written[0]).parent}")
    return 0


def _safe_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".")
    return cleaned or "scenario"


def _cmd_validate(args: argparse.Namespace) -> int:
    from locsec.config.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    estimate = _estimate(scenario, 3)  # nominal, random and the scenario's controller
    print(
        f"{args.scenario}: OK ({scenario.name}: {len(scenario.network.nodes)} nodes, "
        f"{scenario.steps} steps, controller {scenario.controller.name}, "
        f"{scenario.monte_carlo.runs} runs; `locsec run` needs {estimate.describe()})"
    )
    return 0


def _picture_scenario(args: argparse.Namespace, runs: int | None) -> Any:
    """The scenario of ``map``/``animate``, its controller (and ``--run``) checked and the
    memory of a rollout of ``runs`` runs estimated, before anything is computed (``--seed`` and
    ``--particles`` are passed to the rollout as they are). ``runs=None``: the blocks of 10 runs
    up to ``--run`` (what :func:`locsec.output.animation.animation_data` rolls out)."""
    from locsec import memory
    from locsec.config.scenario import load_scenario
    from locsec.control.registry import CONTROLLERS, NO_ALPHA
    from locsec.core.streams import RUN_BLOCK
    from locsec.errors import ValidationError
    from locsec.studies import estimate

    scenario = load_scenario(args.scenario)
    if runs is None:
        total = scenario.monte_carlo.runs
        if args.run >= total:
            raise ValidationError(
                "--run", args.run, f"must be in 0..{total - 1} (the scenario's {total} runs)"
            )
        runs = min(total, (args.run // RUN_BLOCK + 1) * RUN_BLOCK)
    if args.controller is not None and args.controller not in CONTROLLERS:
        choices = sorted(CONTROLLERS)
        raise ValidationError(
            "--controller", args.controller, f"unknown controller; choose one of {choices}"
        )
    name = args.controller or scenario.controller.name
    if args.alpha is not None and name in NO_ALPHA:
        raise ValidationError(
            "--alpha", args.alpha, f"has no effect on the {name} controller (no secrecy parameter)"
        )
    scenario.build_controller(name=args.controller, alpha=args.alpha)
    _Context.scenario = scenario
    what = f"{args.command} {scenario.name}"
    memory.check_memory(
        estimate.estimate_rollouts(
            1,
            runs,
            scenario.steps,
            args.particles or scenario.adversary.particles,
            len(scenario.network.nodes),
            what=what,
        )
    )
    return scenario


def _cmd_map(args: argparse.Namespace) -> int:
    import time

    from locsec.output.maps import MAP_SUFFIXES, check_output_file

    check_output_file(args.out, MAP_SUFFIXES)  # first: a bad --out fails before the slow imports
    _check_stdout()
    tic = time.perf_counter()
    scenario = _picture_scenario(args, args.runs)
    from locsec.output.maps import write_map

    path = write_map(
        scenario,
        args.out,
        args.controller,
        args.alpha,
        args.runs,
        args.seed,
        args.particles,
        resolution=args.resolution,
        bound=not args.no_bound,
    )
    print(
        f"{scenario.name}: wrote {path} ({_policy_label(scenario, args)}, {args.runs} runs, "
        f"{time.perf_counter() - tic:.1f} s)"
    )
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    import time

    from locsec.output.animation import ANIMATION_SUFFIXES, check_writer
    from locsec.output.maps import check_output_file

    check_output_file(args.out, ANIMATION_SUFFIXES)  # first, before the slow imports
    check_writer(args.out)  # an .mp4 without ffmpeg fails now, not after the rollout
    _check_stdout()
    tic = time.perf_counter()
    scenario = _picture_scenario(args, None)
    from locsec.output.animation import animate

    path = animate(
        scenario,
        args.out,
        args.controller,
        args.alpha,
        args.run,
        args.fps,
        args.seed,
        args.particles,
        resolution=args.resolution,
    )
    print(
        f"{scenario.name}: wrote {path} ({scenario.steps + 1} frames of run {args.run}, "
        f"{_policy_label(scenario, args)}, {time.perf_counter() - tic:.1f} s)"
    )
    return 0


def _policy_label(scenario: Any, args: argparse.Namespace) -> str:
    """``"taylor α=4.5"``, or the bare name of a controller without a secrecy parameter."""
    from locsec.control.registry import policy_label

    alpha = scenario.controller.alpha if args.alpha is None else args.alpha
    return policy_label(args.controller or scenario.controller.name, alpha)


class _Context:
    """The scenario of the running command, to name the likely culprit of a non-finite result."""

    scenario: Any = None


def _estimate(scenario: Any, rollouts: int, what: str = "this run") -> Any:
    from locsec.studies import estimate

    return estimate.estimate_rollouts(
        rollouts,
        scenario.monte_carlo.runs,
        scenario.steps,
        scenario.adversary.particles,
        len(scenario.network.nodes),
        what=what,
    )


def _preflight(
    scenario: Any, args: argparse.Namespace, fig2: Sequence[float] | None, fig3: Sequence[float]
) -> None:
    """Check every option and the memory estimate of an experiment before anything starts."""
    from locsec import memory
    from locsec import studies as experiments
    from locsec.control.registry import NO_ALPHA
    from locsec.errors import ValidationError

    resolved = experiments.with_overrides(
        scenario, args.runs, args.seed, args.particles, args.kernel, args.filter
    )
    if fig3 and resolved.controller.name in NO_ALPHA:
        raise ValidationError(
            "--alphas",
            list(fig3),
            f"has no effect: the scenario's controller is {resolved.controller.name!r}, which "
            "has no secrecy parameter",
        )
    alphas = dict.fromkeys((*(fig2 or (resolved.controller.alpha,)), *fig3))
    for alpha in alphas:
        resolved.build_controller(alpha=float(alpha))
    _Context.scenario = resolved
    memory.check_memory(_estimate(resolved, 2 + len(alphas), f"{args.command} {resolved.name}"))


def _preflight_compare(
    scenario: Any,
    args: argparse.Namespace,
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    d_maxes: Sequence[float],
) -> None:
    """Check every controller setting and the memory estimate of a comparison up front."""
    from locsec import memory
    from locsec import studies as experiments
    from locsec.control.registry import CONTROLLERS
    from locsec.errors import ValidationError

    resolved = experiments.with_overrides(
        scenario, args.runs, args.seed, args.particles, args.kernel, args.filter
    )
    # Options of the horizon rows, or of the posterior objective, with nothing to act on.
    posterior = "posterior" in (args.objectives or ())
    det_j = "det_j" in (args.objectives or ("det_j",))  # the only rows --alphas etc. shape
    no_det_j_horizon = "horizon" not in controllers or not det_j
    for option, value, idle, why in (
        ("--alphas", args.alphas, not det_j, "no det_j objective (--objectives)"),
        ("--horizons", args.horizons, "horizon" not in controllers, "no horizon controller"),
        (
            "--horizon-d-max",
            args.horizon_d_max,
            no_det_j_horizon,
            "no horizon controller with the det_j objective",
        ),
        (
            "--horizon-alphas",
            args.horizon_alphas,
            no_det_j_horizon,
            "no horizon controller with the det_j objective",
        ),
        ("--posterior-alphas", args.posterior_alphas, not posterior, "no --objectives posterior"),
    ):
        if value is not None and idle:
            raise ValidationError(option, list(value), f"has no effect: {why} in this comparison")
    for k, name in enumerate(controllers):
        if name not in CONTROLLERS:
            choices = sorted(CONTROLLERS)
            raise ValidationError(
                f"--controllers[{k}]", name, f"unknown controller; choose one of {choices}"
            )
        for d_max in d_maxes if name == "horizon" else (resolved.controller.d_max,):
            variant = experiments.compare_variant(resolved, name, d_max)
            for horizon in horizons if name == "horizon" else (None,):
                options = {} if horizon is None else {"horizon": horizon}
                variant.build_controller(name=name, alpha=float(alphas[0]), **options)
    objectives = args.objectives or ("det_j",)
    posterior = args.posterior_alphas or experiments.DEFAULT_POSTERIOR_ALPHAS
    experiments.check_posterior_controllers(objectives, controllers)
    experiments.check_node_planning(resolved, objectives)
    experiments.check_watchers(resolved, args.adversaries or ())
    for name, horizon, d_max, objective, grid in experiments.compare_settings(
        resolved, controllers, alphas, horizons, d_maxes, (), objectives, posterior
    ):
        if objective != "det_j":
            options = {"objective": objective} | ({} if horizon is None else {"horizon": horizon})
            experiments.compare_variant(resolved, name, d_max).build_controller(
                name=name, alpha=grid[0], **options
            )
    _Context.scenario = resolved
    runs = resolved.monte_carlo.runs
    extra = (
        experiments.DEFAULT_HORIZON_ALPHAS if args.horizon_alphas is None else args.horizon_alphas
    )
    total = (
        experiments.compare_size(
            controllers, alphas, horizons, runs, d_maxes, extra, objectives, posterior
        )
        // runs
    )
    memory.check_memory(_estimate(resolved, total, f"compare {resolved.name}"))


def _report(exp: Any, written: Sequence[Path]) -> None:
    from locsec.sim import metrics

    name = exp.scenario.controller.name
    print(
        f"{exp.scenario.name}: {exp.scenario.monte_carlo.runs} runs, "
        f"{exp.scenario.adversary.particles} particles, seed {exp.scenario.monte_carlo.seed}, "
        f"{exp.wall_seconds:.2f} s"
    )
    print(
        f"  sum_t mean det J: nominal {metrics.mean_det_j(exp.nominal).sum():.3f}, "
        f"random {metrics.mean_det_j(exp.random).sum():.3f}, "
        + ", ".join(
            f"{name} α={a:g} {metrics.mean_det_j(r).sum():.3f}" for a, r in exp.secrecy.items()
        )
    )
    for alpha, psi_value, chi_value, _, deviation, _, arrived in exp.fig3_rows():
        print(
            f"  α={alpha:g}: psi {psi_value:.3f}, chi {chi_value:.3f} m; per run: deviation "
            f"{deviation:.3f} m, arrived {arrived:.0%}"
        )
    folder = Path(written[0]).parent if written else Path(".")
    print(f"  wrote {len(written)} files to {folder}")
    _warn(exp.warnings())


_COMMANDS = {
    "reproduce": _cmd_reproduce,
    "run": _cmd_run,
    "compare": _cmd_compare,
    "sweep": _cmd_sweep,
    "bound": _cmd_bound,
    "validate": _cmd_validate,
    "map": _cmd_map,
    "animate": _cmd_animate,
}


class _Signals:
    """SIGINT and SIGTERM as KeyboardInterrupt while a command runs; one line and exit after.

    While the command runs, either signal raises :class:`KeyboardInterrupt` (the commands clean
    up: staging folders removed, sweep workers stopped) and the exit code is 128 + the signal.
    Once the command is over (``late``), a signal prints one line and exits at once.
    """

    received: int | None = None
    late: bool = False

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        cls.received = signum
        if cls.late:
            _say("locsec: interrupted")
            os._exit(INTERRUPTED.get(signum, 128 + signum))
        raise KeyboardInterrupt

    @classmethod
    def unraisable(cls, info: Any) -> None:
        """A KeyboardInterrupt raised inside a finalizer is swallowed by Python; the signal is
        recorded (``received``), so ``main`` still reports it: print nothing here."""
        if issubclass(info.exc_type, KeyboardInterrupt):
            return
        sys.__unraisablehook__(info)

    @classmethod
    def install(cls) -> dict[int, Any]:
        cls.received, cls.late = None, False
        sys.unraisablehook = cls.unraisable
        previous: dict[int, Any] = {}
        try:
            for sig in INTERRUPTED:
                previous[sig] = signal.signal(sig, cls.handler)
        except ValueError:  # not the main thread: leave signals alone
            pass
        return previous

    @classmethod
    def code(cls) -> int:
        return INTERRUPTED.get(cls.received or signal.SIGINT, 130)


def _say(line: str) -> None:
    """One line on stderr; nothing if stderr is closed (None), unwritable or not UTF-8."""
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass


def _tolerant_streams() -> None:
    """Characters the terminal's encoding lacks (``α`` under ``PYTHONIOENCODING=ascii``) are
    printed escaped, never a UnicodeEncodeError after the results are written."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):  # None, closed, or not a TextIOWrapper
            pass


def _check_stdout() -> None:
    """Refuse, before computing, a standard output that cannot take the report (/dev/full)."""
    try:
        info = os.fstat(sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # captured or closed: nothing to check
        return
    if stat.S_ISCHR(info.st_mode) and info.st_rdev == os.makedev(1, 7):
        raise LocsecError("standard output is /dev/full: the report cannot be written")


def _check_format(fmt: str) -> None:
    """``--format netcdf`` needs xarray (the 'xarray' extra): checked before computing."""
    if fmt == "netcdf":
        from locsec.sim.dataset import require_netcdf

        require_netcdf()


def _check_out(out: str, replace: bool = True) -> None:
    """Check the output folder and standard output before anything is computed (exit 2)."""
    from locsec.store import check_output_folder

    check_output_folder(out, replace=replace)
    _check_stdout()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``locsec`` console script; returns the exit code.

    Called without ``argv`` (as the program), it ends the process itself once the report is
    flushed, so that no signal or failed write during interpreter shutdown prints a traceback:
    every interruption gives one line on stderr and exit code 130 (SIGINT) or 143 (SIGTERM).
    """
    as_program = argv is None
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    _tolerant_streams()
    previous = _Signals.install()
    try:
        try:
            code = _run(argv)
            if _Signals.received is not None and code == 0:  # swallowed in a finalizer
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            _say("locsec: interrupted")
            code = _Signals.code()
        except OSError as exc:  # files are LocsecErrors (locsec.store): this is the report
            if debug:
                raise
            where = exc.filename or "standard output"
            _say(f"locsec: error: cannot write to {where}: {exc.strerror or exc}")
            code = EXIT_USAGE
        if as_program:
            _Signals.late = True
    except KeyboardInterrupt:  # between the command's end and the line above
        _say("locsec: interrupted")
        code = _Signals.code()
    finally:
        if not as_program:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            sys.unraisablehook = sys.__unraisablehook__
    if sys.stdout is None and code == 0:  # closed (`>&-`): the report was lost
        _say("locsec: error: cannot write to standard output: it is closed (the report was lost)")
        code = EXIT_USAGE
    if not as_program:
        return code
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
    except BrokenPipeError:
        pass
    except OSError as exc:
        _say(f"locsec: error: cannot write to standard output: {exc.strerror or exc}")
        code = code or EXIT_USAGE
    _say_flush()
    os._exit(code)


def _say_flush() -> None:
    try:
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass


def _error_line(message: str) -> None:
    """``locsec: error: MESSAGE`` as exactly one line on stderr (line breaks in the message,
    e.g. from a file name, are shown escaped)."""
    text = message.replace("\r", "\\r").replace("\n", "\\n")
    text = text.removeprefix("locsec: error: ")
    _say(f"locsec: error: {text}")


def _run(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the command; user errors become one line and exit code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser = _build_parser()
        if not [a for a in argv if a != "--debug"]:
            parser.print_help()  # the usage on stdout; the one-line error on stderr, exit 2
            raise LocsecError("no command given (see the usage above)")
        args = parser.parse_args(argv)
        from locsec import memory

        memory.set_memory_limit(getattr(args, "max_memory", None))
        with warnings.catch_warnings():
            # Floating-point warnings of extreme inputs stay off stderr (one line per error):
            # every results file is checked for NaN and infinity before it is written.
            warnings.simplefilter("ignore", RuntimeWarning)
            return _COMMANDS[args.command](args)
    except LocsecError as exc:
        if debug:
            raise
        message = str(exc)
        from locsec.store import NonFiniteResult

        if isinstance(exc, NonFiniteResult) and _Context.scenario is not None:
            field, value = _Context.scenario.extreme_field()
            if field:
                message += f"; the most extreme input is {field} = {value!r}"
        _error_line(message)
        return EXIT_USAGE
    except MemoryError:
        if debug:
            raise
        _error_line(
            "ran out of memory (the estimate was too low); use fewer runs, steps or particles"
        )
        return EXIT_USAGE
    except RecursionError:
        if debug:
            raise
        _error_line("an input is nested too deeply")
        return EXIT_USAGE
    except KeyboardInterrupt:
        _say("locsec: interrupted")
        return _Signals.code()
    except BrokenPipeError:  # e.g. `locsec ... | head`: the reader left; nothing to report
        if sys.stderr is not None:
            sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
