"""The ``locsec`` command's argument parser: its subcommands and their options."""

from __future__ import annotations

import argparse
import re
from typing import Any, NoReturn

from locsec import __version__
from locsec.cli import options
from locsec.errors import LocsecError

__all__ = ["Parser", "build_parser"]


class Parser(argparse.ArgumentParser):
    """argparse that reports bad options as a LocsecError (one line, exit 2), and takes options
    only as spelled in full (an abbreviation such as ``--objective`` for ``--objectives`` is
    an unknown option, not silently another one)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        # argparse writes "argument --runs: <the type's message>"; the type's messages already
        # start with the option ("--runs = 'x': ..."), so the prefix would say it twice.
        match = re.match(r"argument (\S+?)(?:/\S+)?: (.*)$", message, re.S)
        if match and match.group(2).startswith(match.group(1).split("/")[0]):
            message = match.group(2)
        command = self.prog.removeprefix("locsec").strip()
        raise LocsecError(f"{command}: {message}" if command else message)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="locsec",
        description="Location secrecy by trajectory control (reproduce the letter, run scenarios).",
    )
    parser.add_argument("--version", action="version", version=f"locsec {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    # --debug is accepted after the command too (default SUPPRESS: it never resets the flag).
    common = Parser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks for errors"
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    add_parser = sub.add_parser

    def sub_parser(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        return add_parser(name, parents=[common], **kwargs)

    # (every sub-command gets the common options: a bound method replaced on this one object)
    sub.add_parser = sub_parser  # type: ignore[method-assign,assignment]

    def memory_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--max-memory",
            type=options.memory_gib,
            default=None,
            metavar="GIB",
            help="refuse work estimated to need more memory than this (default: 80%% of the "
            "machine's memory)",
        )

    def set_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--set",
            type=options.setting,
            action="append",
            default=None,
            metavar="FIELD=VALUE",
            dest="settings",
            help="set one scenario field (repeatable), checked as in the file: a dotted field "
            '(network.sigma, safety.keep_out[0].radius) and a TOML value (2, "posterior", '
            '[1, 2], {objective = "posterior"}; a bare word is a string)',
        )

    def controller_options(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--controller",
            default=None,
            help="controller: a built-in one, a plugin's name (entry points "
            "'locsec.controllers') or package.module:Class (default: the scenario's)",
        )
        p.add_argument(
            "--alpha",
            type=options.one_alpha,
            default=None,
            help="secrecy parameter (default: the scenario's)",
        )

    def mc_options(p: argparse.ArgumentParser, runs_default: int | None) -> None:
        set_option(p)
        p.add_argument(
            "--runs",
            type=options.positive_int("runs"),
            default=runs_default,
            help="Monte Carlo runs"
            + (f" (default {runs_default})" if runs_default else " (default: the scenario's)"),
        )
        p.add_argument(
            "--seed",
            type=options.seed,
            default=0 if runs_default else None,
            help="root random seed (default 0)"
            if runs_default
            else "root random seed (default: the scenario's)",
        )
        p.add_argument(
            "--particles",
            type=options.positive_int("particles"),
            default=None,
            help="adversary particles per run (default: the scenario's)",
        )
        p.add_argument(
            "--kernel",
            type=options.setting_choice("kernel", "adversary.kernel", options.kernels_missing()),
            choices=options.offered("adversary.kernel", options.kernels_missing()),
            default=None,
            help="adversary filter kernel (numba: the 'fast' extra, compiled, both filters, the "
            "double-integrator motion model; auto: numba where installed; default: the "
            "scenario's, auto)",
        )
        p.add_argument(
            "--filter",
            type=options.setting_choice("filter", "adversary.filter"),
            choices=options.offered("adversary.filter"),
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
    rep.add_argument(
        "--force",
        action="store_true",
        help="replace an output folder that another command or scenario wrote",
    )
    mc_options(rep, 100)

    run = sub.add_parser("run", help="run one scenario file (or 'letter')")
    run.add_argument("scenario", help="scenario TOML file, or 'letter' for the built-in one")
    run.add_argument(
        "--out", default=None, help="output folder (default results/<scenario file name>)"
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="replace an output folder that another command or scenario wrote",
    )
    run.add_argument(
        "--alphas",
        type=options.alphas,
        default=None,
        help="comma-separated alphas for the psi/chi trade-off (Fig. 3)",
    )
    controller_options(run)
    mc_options(run, None)

    cmp = sub.add_parser("compare", help="every controller over an alpha grid (Pareto figure)")
    cmp.add_argument(
        "scenario", nargs="?", default="letter", help="scenario TOML file, or 'letter' (default)"
    )
    cmp.add_argument(
        "--controllers",
        type=options.controller_names,
        default=None,
        help="comma-separated controllers (default taylor,exact,horizon,expected)",
    )
    cmp.add_argument(
        "--alphas",
        type=options.alphas,
        default=None,
        help="comma-separated alphas (default 0.1,0.2,0.3,0.5,1,2,3,4,5)",
    )
    cmp.add_argument(
        "--horizons",
        type=options.horizons,
        default=None,
        help="comma-separated horizons of the horizon controller (default 5,10)",
    )
    cmp.add_argument(
        "--horizon-d-max",
        type=options.d_maxes,
        default=None,
        help="comma-separated box bounds D tried for the horizon controller (default inf,0.5,0.3)",
    )
    cmp.add_argument(
        "--horizon-alphas",
        type=options.horizon_alphas,
        default=None,
        help="extra alphas of the horizon controller (default 0.005,0.01,0.02,0.05)",
    )
    cmp.add_argument(
        "--objectives",
        type=options.choices("objectives", options.declared_objectives),
        default=None,
        help="comma-separated secrecy objectives: det_j (the letter's, default), posterior "
        "(the predicted posterior bound; exact and horizon controllers)",
    )
    cmp.add_argument(
        "--posterior-alphas",
        type=options.posterior_alphas,
        default=None,
        help="alphas of the posterior objective (default 10,30,100,300)",
    )
    cmp.add_argument(
        "--adversaries",
        type=options.choices("adversaries", options.declared_adversaries),
        default=None,
        help="comma-separated adversaries that watch every run: applied, nominal, none (input "
        "knowledge), smoother (applied, RTS-smoothed after the mission), rbpf "
        "(Rao-Blackwellised), bootstrap (the bootstrap filter); default: the scenario's own",
    )
    cmp.add_argument("--out", default=None, help="output folder (default results/compare-<name>)")
    cmp.add_argument(
        "--force",
        action="store_true",
        help="replace an output folder that another command or scenario wrote",
    )
    mc_options(cmp, None)

    swp = sub.add_parser("sweep", help="run a sweep file (grid of settings), resumable")
    swp.add_argument("sweep", help="sweep TOML file")
    swp.add_argument("--out", default=None, help="output folder (default results/sweep-<name>)")
    swp.add_argument(
        "--workers",
        type=options.positive_int("workers"),
        default=1,
        help="local processes (default 1)",
    )
    swp.add_argument(
        "--scheduler",
        type=options.scheduler,
        default=None,
        help="Dask scheduler address, or 'local' to start a LocalCluster",
    )
    swp.add_argument(
        "--runs",
        type=options.positive_int("runs"),
        default=None,
        help="Monte Carlo runs of every point (monte_carlo.runs; default: the sweep's)",
    )
    set_option(swp)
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
        type=options.deviations,
        default=None,
        help="comma-separated per-run deviation budgets in m (default "
        "0,2.5,5,6.5,10,16,20,25,30,40,61)",
    )
    bnd.add_argument(
        "--arrive-within",
        type=options.arrive_within,
        default=None,
        metavar="R",
        help="also solve every budget with the final position within R m of the nominal end",
    )
    bnd.add_argument(
        "--targets",
        type=options.choices("targets", options.declared_targets),
        default=None,
        help="comma-separated objectives: final (the bound at the end), mean (its mean over "
        "t = 1..T); default both",
    )
    bnd.add_argument(
        "--starts",
        type=options.int_in("starts", 0, 1000),
        default=0,
        help="random starts per problem besides the structured ones (default 0)",
    )
    bnd.add_argument(
        "--seed",
        type=options.seed,
        default=None,
        help="seed of the random starts (default 0; read only with --starts)",
    )
    bnd.add_argument(
        "--ipopt",
        action="store_true",
        help="solve every problem with IPOPT from the same starts too (the 'nlp' extra)",
    )
    bnd.add_argument("--out", default=None, help="output folder (default results/bound-<name>)")
    bnd.add_argument(
        "--force",
        action="store_true",
        help="replace an output folder that another command or scenario wrote",
    )
    bnd.add_argument("--no-figures", action="store_true", help="write the data only")
    bnd.add_argument("--no-progress", action="store_true", help="no progress bar")
    memory_option(bnd)
    set_option(bnd)

    val = sub.add_parser("validate", help="check a scenario file and say what is wrong")
    val.add_argument("scenario")
    set_option(val)
    memory_option(val)  # validate says which commands the limit would refuse

    def picture_options(p: argparse.ArgumentParser, resolution: int) -> None:
        p.add_argument("scenario", help="scenario TOML file, or 'letter' for the built-in one")
        controller_options(p)
        set_option(p)
        p.add_argument(
            "--seed",
            type=options.seed,
            default=None,
            help="root random seed (default: the scenario's)",
        )
        p.add_argument(
            "--particles",
            type=options.positive_int("particles"),
            default=None,
            help="adversary particles per run (default: the scenario's)",
        )
        p.add_argument(
            "--resolution",
            type=options.int_in("resolution", 2, 2000),
            default=resolution,
            help=f"det J grid points along the longer side (default {resolution})",
        )
        p.add_argument(
            "--force",
            action="store_true",
            help="replace an existing --out file that locsec did not write",
        )
        p.add_argument("--no-progress", action="store_true", help="no status line")
        memory_option(p)

    mp = sub.add_parser(
        "map", help="det J over the plane with the nodes, keep-out zones and the paths (a figure)"
    )
    picture_options(mp, 200)
    mp.add_argument("--out", required=True, help="figure file: .png, .pdf or .svg")
    mp.add_argument(
        "--runs",
        type=options.positive_int("runs"),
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
        type=options.int_in("run", 0, 10**9, "0..R-1 (R: the scenario's Monte Carlo runs)"),
        default=0,
        help="which Monte Carlo run of the scenario (default 0)",
    )
    an.add_argument(
        "--fps", type=options.int_in("fps", 1, 60), default=2, help="frames per second (default 2)"
    )
    return parser
