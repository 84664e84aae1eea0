"""The command contract's error boundary, which every command and script runs inside: a user
error is one line and exit 2, Ctrl-C one line and 130, a full disk one line and 1, and a bug
keeps its traceback."""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress

from leaps_mj.errors import UserError, clip_text

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # the shell's status for SIGINT


def boundary(body: Callable[[], int], name: Callable[[], str]) -> int:
    """Runs ``body`` (a command, or a script's ``main``) and returns its exit status. The error
    boundary: a user error (``UserError``: bad text, value, path, checkpoint, dataset) is one
    line on stderr and exit 2; Ctrl-C is one line and 130; a full disk is one line and 1;
    anything else is a bug and keeps its traceback. ``name()`` names the command in those
    lines."""
    with _noting_interrupts() as interrupted:
        try:
            try:
                status = body()
                sys.stdout.flush()  # a write error on stdout surfaces here, inside the boundary
                interrupted[1] = True  # ended: a Ctrl-C from here on changes nothing
                return status
            except BaseException:
                interrupted[1] = True  # ended: its one line is printed whatever comes now
                _end_progress_bars()
                raise
        except UserError as e:  # ParseError reads FILE:LINE:COL: message
            print(one_line(str(e)), file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"{name()}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except BrokenPipeError:  # e.g. `leaps-mj run ... | head`: the reader left, not an error
            _drop_stdout()
            return 0
        except OSError as e:
            where = f" {e.filename}" if e.filename else " (stdout)"
            if e.errno in (errno.EACCES, errno.EPERM, errno.EROFS):  # a place the user named
                print(f"{name()}: cannot write{where}: {e.strerror}", file=sys.stderr)
                return EXIT_USAGE
            if e.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise
            _drop_stdout()
            print(f"{name()}: cannot write{where}: {e.strerror}", file=sys.stderr)
            return 1
        except Exception:
            if not interrupted[0]:
                raise
            # Ctrl-C inside a native call: MuJoCo's bindings, converting arguments when it came,
            # report it as their own error (a TypeError), not as the KeyboardInterrupt it was
            print(f"{name()}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED


def _end_progress_bars() -> None:
    """Closes the progress bars a command left open when it failed or was interrupted, so that
    the line saying so starts a line of its own, instead of being glued to a bar and followed
    by the bar drawn once more as it is collected."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None:
        for bar in list(getattr(tqdm.tqdm, "_instances", ())):
            with suppress(Exception):  # a broken stderr must not replace the error being ended
                bar.close()


@contextmanager
def _noting_interrupts() -> Iterator[list[bool]]:
    """Ctrl-C as Python's default handler takes it (a KeyboardInterrupt), noted in the first
    flag yielded, so that the error it surfaces as from inside a native call still reads as an
    interrupt. Once the caller sets the second flag (the command has ended, its line is being
    printed), a Ctrl-C is only noted: raised there, it would be a traceback. Only in the main
    thread, and only over the default handler."""
    noted = [False, False]
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield noted
        return

    def note(signum, frame):
        noted[0] = True
        if not noted[1]:
            signal.default_int_handler(signum, frame)

    signal.signal(signal.SIGINT, note)
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def one_line(message: str, limit: int = 500) -> str:
    """A message as one line of at most ``limit`` characters."""
    return clip_text(" ".join(message.split("\n")), limit)


def _drop_stdout() -> None:
    """Points stdout at /dev/null so the interpreter's last flush cannot fail again."""
    with suppress(OSError, ValueError):  # no real file descriptor (e.g. captured by a test)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
