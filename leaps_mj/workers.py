"""Process pools whose workers leave Ctrl-C to the command.

Ctrl-C reaches the whole process group. The command alone answers it (exit 130, one line); a
worker that answered too would print a traceback of its own, and one still running would keep
the command's exit waiting on it. So workers ignore SIGINT, and a command that unwinds (Ctrl-C,
an error) ends them at once with :func:`end_workers`. Workers write nothing the command keeps
(the command writes its outputs), so ending them leaves nothing half-made. (validate's pool
spawns its workers with SIGINT blocked instead, which holds from their first import on.)
"""

from __future__ import annotations

import signal
from concurrent.futures import ProcessPoolExecutor

from leaps_mj.atomic import interrupts_held


def ignore_ctrl_c() -> None:
    """A pool's ``initializer`` (or the first thing one does): this worker ignores SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def end_workers(pool: ProcessPoolExecutor) -> None:
    """Ends ``pool``'s workers now, whatever they are running. SIGKILL: a SIGTERM handler a
    library put in the parent before a fork (Ray's, in the test suite) would keep a worker
    alive. A second Ctrl-C waits until they are ended: cut short, it would leave one for the
    interpreter's exit to wait on."""
    with interrupts_held():
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.kill()
        pool.shutdown(wait=False, cancel_futures=True)
