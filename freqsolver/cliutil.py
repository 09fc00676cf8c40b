"""What the three command lines (freqsolver, timesim, verify) share: help formatting and
the error contract (exit 2 with the field, the value and what is allowed; never a traceback).
The shared options themselves are declared in :mod:`freqsolver.cliopts`."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Mapping

from .cliopts import add_cluster_options  # re-exported: its home is freqsolver.cliopts
from .errors import ModelInputError

__all__ = ["HelpFormatter", "run_cli", "add_cluster_options"]


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keep the description's and epilog's line breaks; append a default that the help
    text does not state already (none for flags and options without a default).

    Parameters
    ----------
    prog, indent_increment, max_help_position, width
        As :class:`argparse.HelpFormatter` (argparse passes them).
    """

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], argparse.SUPPRESS) or not action.option_strings:
            return text
        return text + " (default: %(default)s)"


def run_cli(parser: argparse.ArgumentParser, commands: Mapping[str, Callable], prog: str, argv=None, *,
            input_errors: tuple = (), hint: Callable | None = None) -> int:
    """Parse, dispatch to ``commands[args.command]`` and map errors to exit codes.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        With a required ``command`` sub-parser.
    commands : mapping of str to callable
        Command name -> ``fn(args) -> int``.
    prog : str
        Program name for the messages.
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.
    input_errors : tuple of exception types
        Further exceptions that mean bad input (exit 2), e.g. a missing or corrupt file.
    hint : callable, optional
        ``hint(exc) -> str`` appended to a :class:`ModelInputError` message (e.g. the CLI option).

    Returns
    -------
    int
        The command's code; 2 for bad input (argparse's usage errors included; ``--help`` gives 0);
        1 for other operating-system errors (a file that cannot be written).
    """
    from .allocator import tune_allocator
    from .interrupt import Interrupted, handle_signals

    tune_allocator()  # the numerics' large temporaries: see freqsolver.allocator
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help and usage errors: argparse has printed already
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # e.g. to print the command that continues a run
    try:
        with handle_signals():
            return commands[args.command](args)
    except KeyboardInterrupt as exc:  # SIGINT or SIGTERM: what was written stays; say what and how to go on
        exc = exc if isinstance(exc, Interrupted) else Interrupted()
        kept = "; ".join(exc.kept) if exc.kept else "nothing was written"
        print(f"{prog}: interrupted ({exc.name}): {kept}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # `timesim info run.mcap | head`: the reader left; end quietly as SIGPIPE would
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 128 + 13
    except ModelInputError as exc:
        print(f"{prog}: error: {exc}{hint(exc) if hint else ''}", file=sys.stderr)
        return 2
    except (IsADirectoryError, NotADirectoryError, PermissionError) as exc:  # a path of the wrong kind: bad input
        print(f"{prog}: error: {_os_message(exc)}", file=sys.stderr)
        return 2
    except input_errors as exc:
        print(f"{prog}: error: {_os_message(exc) if isinstance(exc, OSError) else exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # the size checks should have caught it: still no traceback
        print(f"{prog}: error: out of memory ({exc or 'no detail'}): ask for less (a shorter --duration, "
              f"fewer frequencies or channels)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{prog}: error: {_os_message(exc)}", file=sys.stderr)
        return 1


_OS_WHAT = {"IsADirectoryError": "is a directory; a file is expected here",
            "NotADirectoryError": "is not a directory (a part of the path is a file)",
            "PermissionError": "permission denied", "FileNotFoundError": "no such file or directory",
            "FileExistsError": "exists already"}


def _os_message(exc: OSError) -> str:
    """``PATH: what is wrong`` for an operating-system error: the user's path, and the project's own
    words when it raised the error itself (``IsADirectoryError(errno.EISDIR, "...", path)``)."""
    if exc.filename is None:
        return str(exc)
    default = exc.errno is not None and exc.strerror == os.strerror(exc.errno)
    what = _OS_WHAT.get(type(exc).__name__, exc.strerror) if default else exc.strerror
    return f"{exc.filename}: {what}"
