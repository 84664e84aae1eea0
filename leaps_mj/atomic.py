"""Files written whole or not at all: a temporary name beside the target, then a rename."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

from leaps_mj.errors import UserError


def write_text(path: str | Path, text: str) -> Path:
    """Writes ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def partial_name(path: str | Path) -> Path:
    """The temporary name a file is written under before it is renamed into place: hidden, beside
    the target, keeping the suffix (writers choose their format by it)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.partial{path.suffix}")


def refuse_folders(paths: Sequence[str | Path]) -> None:
    """Raises UserError if a folder stands where one of these files is to be written (callers
    check before their work starts; ``staged`` checks again)."""
    for p in map(Path, paths):
        if p.is_dir():
            raise UserError(f"{p}: is a directory; cannot write a file there")


@contextmanager
def staged(paths: Sequence[str | Path]) -> Iterator[list[Path]]:
    """Temporary names for ``paths``, renamed onto them together when the block ends.

    Missing folders above the targets are made first. If the block raises (Ctrl-C included),
    every temporary is removed, so are the folders made, and no target is touched: a command
    that writes several files leaves all of them or none.
    """
    finals = [Path(p) for p in paths]
    refuse_folders(finals)
    tmps = [partial_name(p) for p in finals]
    created: list[Path] = []  # folders made here, removed again (when empty) on failure
    for folder in dict.fromkeys(p.parent for p in finals):
        missing = [folder, *folder.parents]
        missing = [d for d in missing if not d.exists()]
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
    try:
        yield tmps
    except BaseException:
        for t in tmps:
            t.unlink(missing_ok=True)
        for d in reversed(created):
            with suppress(OSError):  # not empty: something else wrote there
                d.rmdir()
        raise
    try:
        with interrupts_held():  # a Ctrl-C now waits until every file is renamed
            for t, p in zip(tmps, finals, strict=True):
                if t.exists():
                    os.replace(t, p)
    finally:
        for t in tmps:  # after a failed rename: no temporary stays behind
            t.unlink(missing_ok=True)


@contextmanager
def interrupts_held() -> Iterator[None]:
    """Holds a Ctrl-C back over a commit (renames, and removing what they replaced): one that
    comes meanwhile is raised as the block ends, so a command stops before its commit or after
    it, never halfway. In the main thread (the only one Python's signal handlers run in)."""
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is None  # a handler not set from Python: left alone
    ):
        yield
        return
    came: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: came.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if came:
        if callable(previous):
            previous(signal.SIGINT, None)
        elif previous == signal.SIG_DFL:
            raise KeyboardInterrupt
