"""A forked worker process that answers one message at a time: the trainer's second core.

:class:`ForkedWorker` forks the trainer's process (the child inherits every object, nothing is
pickled to start it) and runs ``handle(message) -> reply`` for each message it is sent, in
order, one in flight at a time. Messages travel as pickles of numpy arrays (tensors are
converted on both sides: ~15x faster than pickling tensors). A failure in the child comes back
as a :class:`RuntimeError` with its traceback; a child that dies or hangs is named, not waited
for forever. The child ignores Ctrl-C (the trainer handles it and stops the child) and ends
when the trainer's process is gone. A worker may run at a lower scheduling priority (``nice``),
so that it takes the core time that the trainer leaves idle rather than the trainer's.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import sys
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

__all__ = ["ForkedWorker", "can_fork", "cores_for"]

#: how often a waiting side checks that the other one is still alive (seconds)
_POLL_S = 1.0


def can_fork(device: torch.device) -> bool:
    """Whether a trainer on ``device`` can fork a worker: a CPU trainer on Linux (a forked
    process cannot use CUDA; macOS forks unsafely)."""
    return (
        device.type == "cpu"
        and sys.platform.startswith("linux")
        and "fork" in multiprocessing.get_all_start_methods()
    )


def cores_for(processes: int) -> bool:
    """Whether ``processes`` processes of this one's torch threads each fit on the cores this
    process may use (more would only slow each other down)."""
    if hasattr(os, "sched_getaffinity"):
        cores = len(os.sched_getaffinity(0))
    else:
        cores = os.cpu_count() or 1
    return torch.get_num_threads() * int(processes) <= cores


def _numpy(tree: Any) -> Any:
    if isinstance(tree, torch.Tensor):
        return tree.detach().cpu().numpy()
    if isinstance(tree, dict):
        return {k: _numpy(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_numpy(v) for v in tree]
    return tree


def _tensors(tree: Any) -> Any:
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(tree)
    if isinstance(tree, dict):
        return {k: _tensors(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_tensors(v) for v in tree]
    return tree


def _send(conn, obj: Any) -> None:
    conn.send_bytes(pickle.dumps(_numpy(obj), protocol=5))


def _serve(handle, setup, conn, parent_end, parent: int, threads: int, nice: int) -> None:
    """The child: answer each message until ``None`` comes or the parent is gone."""
    parent_end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        os.nice(nice)
    torch.set_num_threads(threads)
    if setup is not None:
        setup()
    while True:
        while not conn.poll(_POLL_S):
            if os.getppid() != parent:
                return
        try:
            message = _tensors(pickle.loads(conn.recv_bytes()))
        except EOFError:
            return
        if message is None:
            return
        try:
            reply = {"reply": handle(message)}
        except Exception:  # reported to the parent, which raises it
            reply = {"error": traceback.format_exc()}
        try:
            _send(conn, reply)
        except (BrokenPipeError, OSError):
            return


class ForkedWorker:
    """A forked child running ``handle`` on the messages :meth:`send` gives it (``name``: what
    it is, for errors; ``setup``: run in the child first; ``nice``: added to the child's
    niceness, lowering its scheduling priority, 0-19); :meth:`receive` waits for the reply to
    the one in flight."""

    def __init__(
        self,
        handle: Callable[[Any], Any],
        name: str,
        setup: Callable[[], None] | None = None,
        nice: int = 0,
    ) -> None:
        if not 0 <= int(nice) <= 19:
            raise ValueError(f"nice must be in 0..19, got {nice}")
        self.name = name
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        threads = torch.get_num_threads()
        args = (handle, setup, child, self._conn, os.getpid(), threads, int(nice))
        self._process = ctx.Process(target=_serve, args=args, daemon=True)
        self._process.start()
        child.close()
        #: whether a message awaits its reply
        self.busy = False

    def send(self, message: Any) -> None:
        """Send a message (the reply to the previous one must have been received)."""
        if self.busy:
            raise RuntimeError(f"{self.name}: a message is still in flight")
        try:
            _send(self._conn, message)
        except (BrokenPipeError, OSError):
            raise RuntimeError(f"{self.name} has ended ({self._exit()})") from None
        self.busy = True

    def ready(self) -> bool:
        """Whether the reply to the message in flight has come."""
        return self.busy and self._conn.poll()

    def receive(self) -> Any:
        """The reply to the message in flight (waited for)."""
        if not self.busy:
            raise RuntimeError(f"{self.name}: no message in flight")
        while not self._conn.poll(_POLL_S):
            if not self._process.is_alive():
                break
        try:
            reply = _tensors(pickle.loads(self._conn.recv_bytes()))
        except EOFError:
            raise RuntimeError(f"{self.name} ended before its reply ({self._exit()})") from None
        self.busy = False
        if "error" in reply:
            raise RuntimeError(f"{self.name} failed:\n{reply['error']}")
        return reply["reply"]

    def _exit(self) -> str:
        self._process.join(timeout=1)
        return f"exit code {self._process.exitcode}"

    def close(self) -> None:
        """Stop the child: at once if a message is in flight, else after it has read ``None``."""
        if self._process is None:
            return
        if not self.busy:
            with contextlib.suppress(BrokenPipeError, OSError):
                _send(self._conn, None)
            self._process.join(timeout=5)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()
        self._conn.close()
        self._process = None
