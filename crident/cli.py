"""The ``crident`` console command.

Every subcommand lives in its own module under :mod:`crident.commands`; each module exposes
``register(subparsers)`` which adds its parser and sets ``func`` to the handler.  The handler takes the
parsed arguments and returns the process exit code.

Errors: a :class:`crident.errors.InputError` (a bad spec, argument or path; the commands convert a
missing or unreadable user file into one, naming the path) is printed as one line on stderr with exit
code 2.  Any other exception is a bug in crident and propagates as such (a traceback, exit code 1).
A closed standard output (``crident guideline ... | head -1``) ends the command quietly with exit code 141
(128 + SIGPIPE, as a shell reports a command killed by a broken pipe).  Ctrl-C (SIGINT) stops the run at
once (:mod:`crident.interrupt`): what was complete is written marked partial (the commands say what), one
line on stderr names what was interrupted, and the exit code is 130 (128 + SIGINT); a second Ctrl-C exits
at once.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
from collections.abc import Sequence

# Only the standard library at the top: ``crident --help`` and every ``crident COMMAND --help`` build the
# parsers without importing numpy's heavier neighbours (scipy.signal, CasADi, Pyomo); each command imports
# what it needs in its handler (``tests/test_cli_startup.py`` checks the import set).

COMMANDS = ("guideline", "signal", "design", "estimate", "reproduce", "monitor", "bench")
EXIT_BROKEN_PIPE = 141
"""Exit code when standard output is closed by the reader (128 + SIGPIPE)."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="crident",
        description="Plant-friendly multivariable system identification: guidelines, signal design, "
        "optimisation-based input design and thesis reproductions.",
    )
    from crident import __version__

    parser.add_argument("--version", action="version", version=f"crident {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"crident.commands.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not part of this build
            if exc.name != f"crident.commands.{name}":
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``crident`` command; returns the exit code.

    A Ctrl-C at any moment, the start-up imports included, ends with one line on stderr and exit code 130
    (never a traceback)."""
    startup = _StartupInterrupt()
    try:
        return _main(argv)
    except KeyboardInterrupt:  # before the command's own handling (building the parsers, importing)
        print("crident: interrupted during start-up", file=sys.stderr)
        return 130
    except Exception:
        if startup.seen:  # a Ctrl-C inside an import can surface as another error (numpy: an ImportError)
            print("crident: interrupted during start-up", file=sys.stderr)
            return 130
        raise
    finally:
        startup.restore()


class _StartupInterrupt:
    """Python's default SIGINT behaviour (raise KeyboardInterrupt) that also records the signal, until the
    command's own handling (:func:`crident.interrupt.guard`) takes over; nothing is installed when SIGINT is
    ignored or handled by someone else, or outside the main thread."""

    def __init__(self) -> None:
        import signal
        import threading

        self.seen = False
        self.previous = None
        if threading.current_thread() is threading.main_thread() \
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self.previous = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum: int, frame: object) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def restore(self) -> None:
        import signal

        if self.previous is not None and signal.getsignal(signal.SIGINT) == self._handler:
            signal.signal(signal.SIGINT, self.previous)


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    args.command_line = "crident " + shlex.join(argv)
    from crident import interrupt
    from crident.errors import InputError

    label = " ".join(str(w) for w in (args.command, getattr(args, "what", None)) if w)  # "estimate frf"
    try:
        with interrupt.guard():
            try:
                code = int(args.func(args) or 0)
            except Exception:
                if interrupt.interrupted():  # a Ctrl-C inside a lazy import can surface as an ImportError
                    raise interrupt.Interrupted(interrupt.current_activity()) from None
                raise
        sys.stdout.flush()
        return code
    except InputError as exc:
        msg = " ".join(str(exc).split())  # one line
        print(f"crident {label}: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt as exc:  # crident.interrupt.Interrupted, or one raised before the guard
        what = str(exc) if isinstance(exc, interrupt.Interrupted) else "interrupted"
        print(f"crident {label}: {what}", file=sys.stderr)
        return interrupt.EXIT_CODE


def _silence_stdout() -> None:
    """Point standard output at the null device, so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (e.g. captured by a test)
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
