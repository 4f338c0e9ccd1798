"""The ``locsec`` command: a thin layer over :mod:`locsec.experiments`.

User errors (bad files, bad options) are printed on one line to stderr with exit code 2; a
traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from locsec import __version__
from locsec.errors import LocsecError

__all__ = ["main"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad options as a LocsecError (one line, exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise LocsecError(f"{self.prog}: {message}")


def _positive_int(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} = {text!r}: must be an integer") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"--{name} = {value}: must be >= 1")
        return value

    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed = {text!r}: must be an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed = {value}: must be >= 0")
    return value


def _alphas(text: str) -> list[float]:
    values = []
    for k, part in enumerate(text.split(",")):
        try:
            value = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--alphas[{k}] = {part!r}: not a number") from None
        if not value >= 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"--alphas[{k}] = {part!r}: must be finite and >= 0")
        values.append(value)
    return values


def _names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise argparse.ArgumentTypeError("--controllers: give at least one name")
    return names


def _horizons(text: str) -> list[int]:
    values = []
    for k, part in enumerate(text.split(",")):
        try:
            value = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--horizons[{k}] = {part!r}: not an integer"
            ) from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"--horizons[{k}] = {value}: must be >= 1")
        values.append(value)
    return values


def _d_maxes(text: str) -> list[float]:
    values = []
    for k, part in enumerate(text.split(",")):
        try:
            value = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--horizon-d-max[{k}] = {part!r}: not a number"
            ) from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"--horizon-d-max[{k}] = {part!r}: must be > 0")
        values.append(value)
    return values


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="locsec",
        description="Location secrecy by trajectory control (reproduce the letter, run scenarios).",
    )
    parser.add_argument("--version", action="version", version=f"locsec {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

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
            choices=("numpy", "numba"),
            default=None,
            help="adversary filter kernel (numba: the 'fast' extra; default: the "
            "scenario's, numpy)",
        )
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.add_argument("--no-figures", action="store_true", help="write the data only")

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
        default=None,
        help="Dask scheduler address, or 'local' to start a LocalCluster",
    )
    swp.add_argument("--no-progress", action="store_true", help="no progress bar")

    val = sub.add_parser("validate", help="check a scenario file and say what is wrong")
    val.add_argument("scenario")
    return parser


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc=desc, disable=not enabled, leave=False)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from locsec import experiments
    from locsec.scenario import letter_scenario

    total = experiments.experiment_size(
        letter_scenario(), experiments.FIG2_ALPHAS, experiments.FIG3_ALPHAS, args.runs
    )
    with _progress_bar(total, not args.no_progress, "reproduce") as bar:
        exp = experiments.reproduce(
            args.runs, args.seed, args.particles, progress=bar.update, kernel=args.kernel
        )
    written = experiments.write_experiment(exp, args.out, figures=not args.no_figures)
    _report(exp, written)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from locsec import experiments
    from locsec.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    fig3 = args.alphas or ()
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
        )
    out = args.out or str(Path("results") / _safe_name(scenario.name))
    written = experiments.write_experiment(exp, out, figures=not args.no_figures)
    _report(exp, written)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from locsec import experiments
    from locsec.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    controllers = args.controllers or experiments.DEFAULT_CONTROLLERS
    alphas = args.alphas or experiments.DEFAULT_ALPHAS
    horizons = args.horizons or experiments.DEFAULT_HORIZONS
    d_maxes = args.horizon_d_max or experiments.DEFAULT_HORIZON_D_MAX
    runs = args.runs or scenario.monte_carlo.runs
    total = experiments.compare_size(controllers, alphas, horizons, runs, d_maxes)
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
        )
    out = args.out or str(Path("results") / f"compare-{_safe_name(scenario.name)}")
    written = experiments.write_comparison(cmp, out, figures=not args.no_figures)
    print(f"{scenario.name}: {runs} runs, {cmp.wall_seconds:.1f} s")
    print(
        f"  {'controller':20s} {'alpha':>6s} {'sum_det_j':>9s} {'chi':>7s} {'effort':>7s} "
        f"{'rmse_T':>7s} {'us':>8s}"
    )
    for row in cmp.rows():
        label = cmp.label(row[0], row[2], row[10])
        alpha = "" if row[1] is None else f"{row[1]:g}"
        print(
            f"  {label:20s} {alpha:>6s} {row[3]:9.3f} {row[6]:7.2f} {row[7]:7.2f} "
            f"{row[8]:7.3f} {row[9]:8.1f}"
        )
    print(f"  wrote {len(written)} files to {Path(written[0]).parent}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from locsec.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    out = args.out or str(Path("results") / f"sweep-{_safe_name(Path(args.sweep).stem)}")
    with _progress_bar(len(sweep.points), not args.no_progress, "sweep") as bar:
        bar.unit = "point"
        try:
            table, computed = run_sweep(sweep, out, args.workers, args.scheduler, bar.update)
        except KeyboardInterrupt:
            print(
                f"locsec: interrupted: finished points are kept in {out}; run the same "
                "command to resume",
                file=sys.stderr,
            )
            return 130
    print(
        f"{args.sweep}: {len(sweep.points)} points ({computed} computed now, "
        f"{len(sweep.points) - computed} already done); table {table}"
    )
    return 0


def _safe_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".")
    return cleaned or "scenario"


def _cmd_validate(args: argparse.Namespace) -> int:
    from locsec.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    print(
        f"{args.scenario}: OK ({scenario.name}: {len(scenario.network.nodes)} nodes, "
        f"{scenario.steps} steps, controller {scenario.controller.name}, "
        f"{scenario.monte_carlo.runs} runs)"
    )
    return 0


def _report(exp: Any, written: Sequence[Path]) -> None:
    from locsec import metrics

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
    for alpha, psi_value, chi_value in exp.fig3_rows():
        print(f"  α={alpha:g}: psi {psi_value:.3f}, chi {chi_value:.3f} m")
    folder = Path(written[0]).parent if written else Path(".")
    print(f"  wrote {len(written)} files to {folder}")


_COMMANDS = {
    "reproduce": _cmd_reproduce,
    "run": _cmd_run,
    "compare": _cmd_compare,
    "sweep": _cmd_sweep,
    "validate": _cmd_validate,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``locsec`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        args = _build_parser().parse_args(argv)
        return _COMMANDS[args.command](args)
    except LocsecError as exc:
        if debug:
            raise
        print(f"locsec: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("locsec: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `locsec ... | head`: the reader left; nothing to report
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
