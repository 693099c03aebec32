"""Ctrl-C and SIGTERM around code that must not be cut in half, or that swallows the interruption.

The CLI answers both signals with a ``KeyboardInterrupt`` in the main thread (SIGTERM's carries
:data:`SIGTERM_INTERRUPT`), so that every ``finally`` runs. Two kinds of code need more:

* :func:`deferred_signals`: what a signal must not cut in half notes it and acts on it after the block;
* :func:`interrupts_kept`: native code that turns a ``KeyboardInterrupt`` raised in its Python callbacks into a
  status and returns (CasADi's IPOPT interface warns ``KeyboardInterruptException`` and reports a failed solve)
  stops early as it does, and the interruption is raised again after it, so that it still stops the caller.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["SIGTERM_INTERRUPT", "deferred_signals", "interrupts_kept"]

#: The argument of the KeyboardInterrupt that SIGTERM raises (Ctrl-C's has none).
SIGTERM_INTERRUPT = "SIGTERM"

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def deferred_signals():
    """Ctrl-C and SIGTERM noted, not acted on, during the block; acted on after it (in the main thread only).

    For what a signal must not cut in half: a local Dask cluster's start or close (a half-started one made Dask's
    exit hook fail with a traceback) and a pool's fork of its workers (an interrupt raised in ``os.fork``'s
    after-fork hooks is ignored, and was lost). Elsewhere, e.g. in a worker thread, the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    old = {sig: signal.signal(sig, lambda signum, frame: noted.append(signum)) for sig in _SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if noted:
            signal.raise_signal(noted[0])  # its own handler now: KeyboardInterrupt (the CLI's for SIGTERM)


@contextlib.contextmanager
def interrupts_kept():
    """Ctrl-C and SIGTERM act as usual during the block, and are raised again after it if the block swallowed them.

    The signal's own handler runs (the CLI's raises ``KeyboardInterrupt``, which stops e.g. an IPOPT solve at its
    next callback); if the block then returns, or raises anything but a ``KeyboardInterrupt``, a
    ``KeyboardInterrupt`` (with :data:`SIGTERM_INTERRUPT` for SIGTERM) is raised in its place. Outside the main
    thread the block runs as it is.

    Examples
    --------
    >>> import signal
    >>> try:
    ...     with interrupts_kept():
    ...         try:
    ...             signal.raise_signal(signal.SIGINT)  # a library that catches the interruption
    ...         except KeyboardInterrupt:
    ...             pass
    ... except KeyboardInterrupt:
    ...     print("still interrupted")
    still interrupted
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    old = {sig: signal.getsignal(sig) for sig in _SIGNALS}
    ours = {sig: _noting(noted, old[sig]) for sig in _SIGNALS}
    for sig in _SIGNALS:
        signal.signal(sig, ours[sig])
    try:
        yield
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        if noted:
            raise _interruption(noted[0]) from exc
        raise
    else:
        if noted:
            raise _interruption(noted[0])
    finally:
        for sig in _SIGNALS:
            if signal.getsignal(sig) is ours[sig]:  # a handler may have replaced itself (the CLI's second SIGTERM)
                signal.signal(sig, old[sig])


def _noting(noted: list[int], old):
    """A handler that notes the signal, then does what ``old`` would (Python's default for SIGINT raises)."""
    def handler(signum, frame):
        noted.append(signum)
        if callable(old):
            old(signum, frame)
        elif signum == signal.SIGINT and old == signal.default_int_handler:
            raise KeyboardInterrupt
        elif old == signal.SIG_DFL:  # the default action (SIGTERM: end the process), taken at once
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)
    return handler


def _interruption(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt(SIGTERM_INTERRUPT) if signum == signal.SIGTERM else KeyboardInterrupt()
