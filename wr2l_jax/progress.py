"""What a long, silent step is doing, and blocking XLA calls that Ctrl-C still stops.

XLA compiles and runs programs in C++. While the main thread is inside such a call, Python's SIGINT handler waits
until the call returns (minutes for an MJX training chunk on a CPU), and nothing gets printed meanwhile.

* :func:`phase` prints its name, then a heartbeat (name, the step it is at, elapsed seconds) every few seconds until
  it ends.
* :func:`interruptible` runs the blocking call in a worker thread while the main thread waits in short timeouts,
  so Ctrl-C raises ``KeyboardInterrupt`` at once. The worker itself cannot be stopped: :func:`busy` tells the
  caller that only ``os._exit`` ends the process promptly then.
* :func:`deferred_interrupt` holds Ctrl-C until a block of writes is done, so a run never stops half-saved.
"""

from __future__ import annotations

import contextlib
import contextvars
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from tqdm.auto import tqdm

HEARTBEAT_S = 5.0  # at most this long without a line while a phase runs
_POLL_S = 0.1  # how soon the waiting main thread sees Ctrl-C
_WORKERS: set[threading.Thread] = set()

T = TypeVar("T")


def say(message: str, enabled: bool = True) -> None:
    """One timestamped line on stderr (through tqdm, so it lands above a progress bar)."""
    if enabled:
        tqdm.write(f"[wr2l {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr)
        sys.stderr.flush()


class Phase:
    """A running :func:`phase`; :meth:`doing` names the step inside it that its heartbeat reports."""

    def __init__(self, short: str, enabled: bool):
        self.short, self.enabled, self.step = short, enabled, None
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def doing(self, step: str) -> None:
        """Say ``short: step (at N s)`` now; the heartbeats that follow name ``step``."""
        self.step = step
        say(f"{self.short}: {step} (at {self.elapsed():.0f} s)", self.enabled)

    def heartbeat(self) -> str:
        """``short (step) … N s``."""
        at = f" ({self.step})" if self.step else ""
        return f"{self.short}{at} … {self.elapsed():.0f} s"


@contextlib.contextmanager
def phase(name: str, enabled: bool = True, every: float = HEARTBEAT_S, short: str | None = None) -> Iterator[Phase]:
    """Say ``name`` now and ``name … N s`` (``short`` for a long name, with the step :meth:`Phase.doing` named
    last) every ``every`` seconds until the block ends."""
    say(name, enabled)
    current = Phase(short or name, enabled)
    if not enabled:
        yield current
        return
    done = threading.Event()

    def beat() -> None:
        while not done.wait(every):
            say(current.heartbeat())

    threading.Thread(target=beat, name="wr2l-heartbeat", daemon=True).start()
    try:
        yield current
    finally:
        done.set()


def interruptible(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)``, run in a worker thread (with the caller's context variables) while this thread waits."""
    result: dict[str, Any] = {}
    context = contextvars.copy_context()

    def work() -> None:
        try:
            result["value"] = context.run(fn, *args)
        except BaseException as err:  # handed to the waiting thread, which raises it
            result["error"] = err

    # A daemon: an interrupted process must not wait at exit for a compile nobody wants any more.
    worker = threading.Thread(target=work, name="wr2l-xla", daemon=True)
    _WORKERS.add(worker)
    worker.start()
    while worker.is_alive():
        worker.join(_POLL_S)
    _WORKERS.discard(worker)
    if "error" in result:
        raise result["error"]
    return result["value"]


def busy() -> bool:
    """Whether a worker of :func:`interruptible` is still inside its call (its caller was interrupted)."""
    return any(worker.is_alive() for worker in _WORKERS)


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Hold a Ctrl-C that arrives inside the block and deliver it when the block ends."""
    if threading.current_thread() is not threading.main_thread():  # only the main thread receives signals
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        # None: a handler set outside Python, which cannot be put back; the default one is the nearest.
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        if caught and callable(previous):
            previous(signal.SIGINT, None)  # Python's own handler raises KeyboardInterrupt
