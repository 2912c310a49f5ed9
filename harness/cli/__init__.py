"""The `harness` command: one command line for every mechanism.

``harness SUBCOMMAND [--mechanism NAME] ...`` (default mechanism ``ballbeam``). The
parser is built for the mechanism named: its model options (``--ball``), its design's
set point (``--r0``, ``--target``), its MuJoCo setups (``--plant``) and its sensors
appear where they apply. Every subcommand runs for every mechanism that can support it
(a study needing a designed controller, an MJCF or a paper audit says so in one line,
exit 2). ``--plugin MODULE`` imports MODULE first (it registers more mechanisms);
installed packages register theirs through the ``harness.mechanisms`` entry points.
``harness compare`` needs no mechanism: it is dispatched before any is loaded (no plugin,
entry point, MuJoCo or native build), and so is a mistyped subcommand's one-line error.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import warnings

from ..api.arguments import MJCF_COMMANDS

__all__ = ["main", "SUBCOMMANDS"]

#: Subcommand -> its module under harness.cli (each has add_parser and run).
SUBCOMMANDS = {"validate": "validate", "simulate": "simulate", "params": "params",
               "power": "power", "roa": "roa", "sensors": "sensors", "design": "design",
               "audit": "audit", "bench": "bench", "view": "view", "mechanisms": "mechanisms",
               "compare": "compare", "fit": "fit", "tune": "tune"}

DESCRIPTION = ("A physics-validation harness for mechanisms with parallel kinematics modelled "
               "as systems with geometric constraints (after Krasinskiy): MuJoCo against the "
               "exact reduced models derived from T, Pi, F(q) = 0 and Q (Shulgin's form in "
               "redundant coordinates and the classical form with multipliers), over regions of "
               "initial states, open loop or under an LQR designed by the paper's method.")


def _peek(argv: list[str], option: str) -> list[str]:
    """Every value of `option` in argv (``--opt V`` or ``--opt=V``), before parsing."""
    out = []
    for k, arg in enumerate(argv):
        if arg == option and k + 1 < len(argv):
            out.append(argv[k + 1])
        elif arg.startswith(option + "="):
            out.append(arg.split("=", 1)[1])
    return out


def version_text() -> str:
    from ..versions import DISTRIBUTION, version_of
    return (f"harness {version_of(DISTRIBUTION) or 'unknown'} (MuJoCo "
            f"{version_of('mujoco') or 'not installed'}, Python {sys.version.split()[0]})")


def mjcf_options(argv: list[str]) -> dict[str, str]:
    """The MJCF import's options given in `argv` (``--mjcf``, ``--key``, ...; the last of
    each), before parsing: the mechanism, hence the parser, depends on them."""
    from ..mechanisms.from_mjcf import IMPORT_OPTIONS
    out = {}
    for name in IMPORT_OPTIONS:
        got = _peek(argv, f"--{name.replace('_', '-')}")
        if got:
            out[name] = got[-1]
    return out


def mechanism_of_file(options: dict[str, str]):
    """The mechanism of the import's `options` (:func:`mjcf_options`), registered (read by
    :func:`harness.api.reading.mechanism_of_file`, which the API shares)."""
    from ..api.reading import mechanism_of_file as read
    return read(options)


def build_parser(mechanism):
    from ..mechanisms import DEFAULT_MECHANISM
    from .options import Parser
    parser = Parser(prog="harness", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=version_text())
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="import MODULE first (it registers more mechanisms)")
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND")
    for name, module in SUBCOMMANDS.items():
        importlib.import_module(f"{__name__}.{module}").add_parser(sub, mechanism)
    for name, p in sub.choices.items():
        if name in NO_MECHANISM:
            continue                # takes --mechanism and --plugin of its own (ignored)
        p.add_argument("--mechanism", default=DEFAULT_MECHANISM, metavar="NAME",
                       help=f"the mechanism (default {DEFAULT_MECHANISM}; this parser: "
                            f"{mechanism.name}; see `harness mechanisms`)")
        p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                       help="import MODULE first (it registers more mechanisms)")
        if name in MJCF_COMMANDS:
            _add_mjcf_options(p)
    return parser


#: The subcommands that take a closed-chain MJCF of the user's own (--mjcf FILE.xml):
#: MJCF_COMMANDS, shared with the API (harness.api.arguments).
#: The subcommands that need no mechanism: dispatched before any is loaded (no plugin, no
#: entry point, no MuJoCo, numba, sympy or native build); each module has ``main(argv)``.
NO_MECHANISM = ("compare",)


def _add_mjcf_options(p) -> None:
    g = p.add_argument_group("your own MJCF (instead of --mechanism)")
    g.add_argument("--mjcf", metavar="FILE.xml",
                   help="derive the exact model of this closed-chain MJCF and run it (hinge/"
                        "slide joints, connect/weld/joint/tendon equalities, tendons, "
                        "motor/position/general actuators)")
    g.add_argument("--key", metavar="NAME",
                   help="with --mjcf: the keyframe of the reference configuration (qpos0)")
    g.add_argument("--independent", metavar="JOINT,..",
                   help="with --mjcf: the joints of the independent coordinates (chosen by "
                        "pivoted QR so that condition (3) holds at the reference)")
    g.add_argument("--ctrl", metavar="NAME=V,..",
                   help="with --mjcf: hold these actuators' controls (the others at 0)")
    g.add_argument("--region", metavar="NAME=HALFWIDTH,..",
                   help="with --mjcf: half-widths of the region about the reference, over the "
                        "independent coordinates and rates (default +-0.1 rad / +-0.01 m "
                        "within 90 %% of the joint ranges, +-0.2 rad/s / +-0.02 m/s)")
    g.add_argument("--rank-tol", metavar="T",
                   help="with --mjcf: a constraint row whose pivot is below T (relative, in "
                        "(0, 1)) in the pivoted QR at the reference is a combination of the "
                        "others and dropped (default round-off: max(rows, columns) eps; a "
                        "file whose loops close only to its printed digits needs more, and "
                        "the refusal names the gap)")


@contextlib.contextmanager
def _deprecations_shown():
    """Deprecation warnings of the declarations loaded (a --plugin, an entry point) on
    stderr as ``harness: warning: ...``; Python hides those raised outside __main__."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DeprecationWarning)
        try:
            yield
        finally:
            for w in caught:
                if issubclass(w.category, DeprecationWarning):
                    print(f"harness: warning: {w.message}", file=sys.stderr)
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _subcommand(argv: list[str]) -> str | None:
    """The subcommand argv names (its first word that is not an option nor the value of a
    top-level ``--plugin``), known or not; None when there is none, or when a ``--help`` or
    ``--version`` before it asks for the full parser."""
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--plugin":
            skip = True
        elif arg in ("-h", "--help", "--version"):
            return None
        elif not arg.startswith("-"):
            return arg
    return None


def _unknown_subcommand(word: str) -> int:
    """A mistyped subcommand, in argparse's words and one line (exit 2), before anything
    (an MJCF, a plugin) is read for it."""
    import difflib
    close = difflib.get_close_matches(word, list(SUBCOMMANDS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    print(f"harness: error: argument SUBCOMMAND: invalid choice: {word!r} (choose from "
          f"{', '.join(map(repr, SUBCOMMANDS))}){hint} (see harness --help)", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    word = _subcommand(argv)
    if word is not None and word not in SUBCOMMANDS:
        return _unknown_subcommand(word)
    if word in NO_MECHANISM:
        # Before any mechanism, plugin or entry point is loaded: compare reads run files.
        return importlib.import_module(f"{__name__}.{SUBCOMMANDS[word]}").main(argv)
    return _main(argv, word or "harness")


def _main(argv: list[str], command: str) -> int:
    from ..api.reading import import_plugins, resolve_mechanism
    from .options import CLIError, run_command
    names = _peek(argv, "--mechanism")
    try:
        with _deprecations_shown():
            import_plugins(_peek(argv, "--plugin"))
        mechanism = resolve_mechanism(command, names[-1] if names else None,
                                      mjcf_options(argv))
    except CLIError as exc:
        print(f"harness {command}: error: {exc}", file=sys.stderr)
        return 2
    parser = build_parser(mechanism)
    if not argv:
        parser.print_help()
        return 0
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    args.argv = argv        # which flags were given: the flag an error blames
    module = importlib.import_module(f"{__name__}.{SUBCOMMANDS[args.command]}")

    def handler(args):
        from ..plant import mujoco_log
        from . import common
        # No MUJOCO_LOG.TXT in the working directory: a command with a run directory
        # routes MuJoCo's log there; the others leave it on stderr only.
        with mujoco_log(None):
            return module.run(args, common.configured(args, mechanism))
    return run_command(args.command, handler, args, mechanism)
