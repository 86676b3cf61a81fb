"""``valid-sklearn`` command line: parse, call the public functions, write files.

One module per command (:mod:`.evaluate`, :mod:`.fit`, :mod:`.verify`, :mod:`.stream`,
:mod:`.export`, :mod:`.demo`), listed here (:data:`COMMANDS`), over one input grammar
(:mod:`._inputs`) and the parser's helpers (:mod:`._parser`). Bad input ends with a
one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence

# The commands do no linear algebra with numpy: a pool of BLAS threads, started when numpy
# loads, would only burn CPU (0.1 s of it at start-up on 2 cores). A user's setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402 - after the BLAS setting

from .. import __version__  # noqa: E402
from .._progress import ENV as PROGRESS_ENV  # noqa: E402
from . import demo, evaluate, export, fit, stream, verify  # noqa: E402
from ._inputs import Fail  # noqa: E402

__all__ = ["EXIT_BAD_INPUT", "build_parser", "main"]

#: The commands, in the order ``--help`` lists them; each module adds its own parser.
COMMANDS = (demo, evaluate, fit, verify, stream, export)
EXIT_BAD_INPUT = 2
#: the shell's status for a program ended by Ctrl-C (128 + SIGINT)
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="valid-sklearn",
        description="VaLID late fusion: verify LiDAR 3D detections with camera 2D detections, "
        "and evaluate them exactly as the KITTI devkit does. Run 'valid-sklearn COMMAND "
        "--help' for each command.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bars (default: on a terminal only)",
    )
    common.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    for command in COMMANDS:  # each command adds its own options
        command.add_parser(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``valid-sklearn`` and ``python -m valid_sklearn``."""
    args = build_parser().parse_args(argv)
    if args.progress is not None:  # every bar, the verifier's training bars included
        os.environ[PROGRESS_ENV] = "1" if args.progress else "0"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _warning_printer(args.command)
            args.func(args)
    except (Fail, ValueError, OSError, KeyError) as exc:
        if args.debug:
            raise
        print(f"valid-sklearn {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"valid-sklearn {args.command}: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        if args.debug:
            raise
        hint = " (try fewer frames with --frames)" if hasattr(args, "frames") else ""
        print(
            f"valid-sklearn {args.command}: error: out of memory; expected inputs that fit" + hint,
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except Exception as exc:  # the promise: one line, never a traceback without --debug
        if args.debug:
            raise
        print(
            f"valid-sklearn {args.command}: error: unexpected {type(exc).__name__}: "
            f"{_one_line(exc)} (rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    return 0


def _warning_printer(command: str):
    """Warnings as the command's own one-line messages, not Python's ``path:line:`` form
    with a source line a user did not write."""

    def show(message, category, filename, lineno, file=None, line=None):
        from ..tables import ValidSklearnWarning

        kind = "" if issubclass(category, ValidSklearnWarning) else f" ({category.__name__})"
        text = " ".join(str(message).split())
        print(f"valid-sklearn {command}: warning{kind}: {text}", file=file or sys.stderr)

    return show


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, KeyError) and exc.args:
        text = f"missing key {exc.args[0]!r}"
    return " ".join(text.split())
