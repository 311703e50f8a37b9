"""Stopping on a signal without leaving half-written output behind.

Two pieces:

- :func:`handle_signals`, called by the command line once per command, makes SIGINT, SIGTERM and
  SIGHUP raise :class:`Interrupted` in the main thread. The exception unwinds through every
  ``finally`` and ``except BaseException`` on the way (the dataset writer's cleanup among them),
  and the process then exits with status 128 + signum after one line on stderr, no traceback.
  Only the first signal raises: a second Ctrl-C while the first one is being handled must not cut
  the cleanup short.
- :class:`SignalGuard`, used by :func:`imusim.dataset.writer.write_dataset` around a write, lets at
most
  one signal interrupt the write, defers every later one until the cleanup is done, and defers
  all of them while :meth:`SignalGuard.hold` is active (creating the partial folder, committing
  the dataset, removing it again). A signal whose disposition is the default one (SIGTERM in a
  plain Python script) is turned into :class:`Interrupted` for the cleanup and then delivered
  again with its default disposition, so the process still ends by that signal.

Both only act in the main thread (the only one Python delivers signals to); elsewhere they do
nothing. Only the standard library is imported, so ``imusim --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = [
    "SIGNALS",
    "Interrupted",
    "SignalGuard",
    "handle_signals",
    "signal_name",
    "worker_signals",
]

#: The signals that stop a run cleanly: Ctrl-C, ``kill`` and the terminal closing.
SIGNALS: tuple[int, ...] = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for 15, or ``"signal N"`` for a number Python has no name for."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(SystemExit):
    """A termination signal, raised in the main thread so that cleanup code runs.

    A :class:`SystemExit`, so that ``except Exception`` does not swallow it, click does not turn
    it into "Aborted!", and an uncaught one ends the process with status ``128 + signum`` (what a
    shell reports for a process killed by that signal) and no traceback.

    Parameters
    ----------
    signum : int
        The signal received.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum

    def __str__(self) -> str:
        return f"interrupted by {signal_name(self.signum)}"


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


# --------------------------------------------------------------------------------------------
# The command line's handlers
# --------------------------------------------------------------------------------------------


class _CommandSignals:
    """The handlers of one command: the first signal raises, later ones are ignored."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.previous: dict[int, Any] = {}
        self.received: int | None = None

    def install(self) -> None:
        for s in SIGNALS:
            old = signal.getsignal(s)
            # An ignored signal stays ignored (``nohup imusim ...`` must survive the hangup), and
            # a handler installed from C (getsignal gives None) is not ours to replace.
            if old is None or old is signal.SIG_IGN:
                continue
            self.previous[s] = old
            signal.signal(s, self.handler)

    def handler(self, signum: int, frame: Any) -> None:
        if os.getpid() != self.pid:
            # A forked worker (the Monte Carlo pool) inherits this handler; it keeps the
            # behaviour it had before, so that terminating the pool stays immediate.
            _deliver_as_before(signum, self.previous.get(signum, signal.SIG_DFL), frame)
            return
        if self.received is not None:
            return  # already stopping: let the cleanup of the first signal finish
        self.received = signum
        raise Interrupted(signum)

    def close(self) -> None:
        """Restore the previous handlers, or say in one line why the command stopped."""
        if self.received is None:
            if _main_thread():
                for s, old in self.previous.items():
                    signal.signal(s, old)
            return
        # Stopping: the handlers stay and keep ignoring signals until the process has exited,
        # so that one more Ctrl-C on the way out cannot print a KeyboardInterrupt traceback.
        name = signal_name(self.received)
        try:
            print(
                f"error: interrupted by {name}; stopped without leaving a partial output",
                file=sys.stderr,
                flush=True,
            )
        except (OSError, ValueError):
            pass  # the terminal is gone (SIGHUP): nowhere to say it, the status still tells


def _deliver_as_before(signum: int, previous: Any, frame: Any) -> None:
    """Act on ``signum`` as the disposition ``previous`` would have."""
    if callable(previous):
        previous(signum, frame)
    elif previous is signal.SIG_DFL:
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)


def worker_signals() -> None:
    """In a forked worker: Ctrl-C is the parent's to handle, and SIGTERM ends the worker at once.

    The terminal sends SIGINT to the whole process group; the parent then terminates its workers
    (SIGTERM to each), which must kill a worker even inside numpy, whatever handler it
    inherited from the parent by the fork.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)


def handle_signals() -> None:
    """Make SIGINT, SIGTERM and SIGHUP stop the current command cleanly.

    Called by the command line at the start of every command. The first of these signals raises
    :class:`Interrupted` in the main thread, which unwinds through the dataset writer's cleanup
    (the partial folder is removed, an existing dataset is left as it was) and ends the process
    with status 128 + signum and one line on stderr; later signals are ignored from then on.
    When called inside a click command that ends without a signal, the previous handlers come
    back (so that tests invoking the command line in-process keep their own Ctrl-C).
    """
    if not _main_thread():
        return
    state = _CommandSignals()
    state.install()
    try:
        import click

        ctx = click.get_current_context(silent=True)
    except ImportError:  # pragma: no cover - click is a dependency
        ctx = None
    if ctx is not None:
        ctx.find_root().call_on_close(state.close)


# --------------------------------------------------------------------------------------------
# The writer's guard
# --------------------------------------------------------------------------------------------


class SignalGuard:
    """Let at most one signal interrupt a block, and none while :meth:`hold` is active.

    Use as a context manager around a whole operation that cleans up after itself::

        with SignalGuard() as guard:
            try:
                with guard.hold():
                    create_temporary_state()
                work()
                with guard.hold():
                    commit()
            except BaseException:
                with guard.hold():
                    clean_up()
                raise

    The first signal is acted on at once, as the handler installed before would have (usually
    by raising KeyboardInterrupt or :class:`Interrupted`); a signal with the default
    disposition raises :class:`Interrupted` instead and is delivered again, with its default
    disposition, when the guard is left. Signals arriving after the first, or while held, are
    recorded; those the first did not already stand for are delivered when the hold ends or the
    guard is left. Outside the main thread the guard does nothing.

    Python runs a signal handler in whatever code the main thread is executing, and an
    exception raised in a weakref callback, a ``__del__`` or a garbage collection is printed and
    dropped: the first signal's exception can be lost that way, and the work would go on with
    every later signal deferred. A loop over the guarded work calls :meth:`check` at each step,
    which raises the first signal's exception again if it was lost.
    """

    def __init__(self) -> None:
        self._previous: dict[int, Any] = {}
        self._raised: int | None = None
        self._first: BaseException | None = None  # the exception the first signal raised
        self._redeliver: int | None = None
        self._pending: list[int] = []
        self._held = 0
        self._active = False

    def __enter__(self) -> SignalGuard:
        if not _main_thread():
            return self
        for s in SIGNALS:
            old = signal.getsignal(s)
            if old is None or old is signal.SIG_IGN:
                continue
            self._previous[s] = old
            signal.signal(s, self._handler)
        self._active = True
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._active:
            return
        self._active = False
        for s, old in self._previous.items():
            signal.signal(s, old)
        if self._redeliver is not None:
            # The default disposition of the first signal ends the process: now that the
            # cleanup is done, let it.
            signal.raise_signal(self._redeliver)
        for s in dict.fromkeys(self._pending):
            if s != self._raised:
                # A signal the first one does not stand for (SIGTERM after a Ctrl-C): act on it
                # now that the cleanup is done, as the restored disposition says.
                _deliver_as_before(s, self._previous[s], None)

    def check(self) -> None:
        """Raise the first signal's exception again: its handler ran, but the exception did not
        get here (a weakref callback or a ``__del__`` it was raised in dropped it)."""
        if self._active and not self._held and self._first is not None:
            raise self._first.with_traceback(None)

    @contextlib.contextmanager
    def hold(self) -> Iterator[None]:
        """Defer every signal while the block runs; the first one is acted on at its end.

        When the block raises, recorded signals stay pending until the guard is left, so that
        the cleanup that follows is not interrupted.
        """
        self._held += 1
        try:
            yield
        finally:
            self._held -= 1
        if self._active and not self._held and self._raised is None and self._pending:
            self._act(self._pending.pop(0), None)

    def _handler(self, signum: int, frame: Any) -> None:
        if self._held or self._raised is not None:
            self._pending.append(signum)
            return
        self._act(signum, frame)

    def _act(self, signum: int, frame: Any) -> None:
        previous: Callable | Any = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            try:
                previous(signum, frame)
            except BaseException as exc:
                self._raised, self._first = signum, exc
                raise
            return
        # SIG_DFL would end the process here and now, leaving the partial state behind:
        # unwind first, end the process when the guard is left.
        self._raised = self._redeliver = signum
        self._first = Interrupted(signum)
        raise self._first
