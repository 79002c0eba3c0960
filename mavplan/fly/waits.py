"""Bounded, spoken waits: every wait of ``mavplan fly`` says what it waits for, what it sees, and gives up.

A :class:`Wait` names what it waits for (``"uav1 armed"``), its bound in
seconds on a stated clock (``"vehicle"``: the vehicle's own seconds, which a
SITL at speed-up S runs S times faster than the wall; ``"wall"``: the local
clock), the option that sets the bound, and a function that describes what is
seen now and by how much it misses (``"disarmed, refused: Arm: Gyros
inconsistent"``, ``"r 131 m (hold 80 m), height 140 m (hold 120 m)"``).

The :class:`WaitBoard` runs them: a line when a wait starts, another at least
every ``every_s`` (10) wall seconds while it lasts, and on time-out a
:class:`WaitTimeout` whose message names the wait, its bound, what it saw and
every vehicle's state.  The flight then takes its safe action (LOITER, or RTL
with ``--on-abort rtl``) and ``mavplan fly`` exits 1.

Two ways to wait: :meth:`WaitBoard.wait` polls a predicate; :meth:`WaitBoard.open`
returns a :class:`Waiting` whose :meth:`Waiting.tick` a loop calls between its
own steps (arming retries, upload retries, a pilot reading positions).
Vehicle-time bounds are integrated as wall time x the vehicle's measured
speed-up (``rate``), sampled at each tick, so they hold before the vehicle's
clock fit is ready (rate 1: the bound is then longer in wall time, never shorter).
The clock and sleep are injectable: tests run the board on a fake clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

#: Wall seconds between two progress lines of one wait (at most).
EVERY_S = 10.0
#: Clocks a bound may be stated in.
CLOCKS = ("vehicle", "wall")


class WaitTimeout(Exception):
    """A wait ran past its bound; the message names what, the bound, what was seen and each vehicle's state."""


class WaitAborted(Exception):
    """The flight is being made safe while a wait was open (the abort event was set)."""


@dataclass
class Wait:
    """One bounded wait (see the module docstring).

    ``what``: what is awaited, as a phrase (``"uav1 armed"``); ``bound_s``: seconds on ``clock``
    (``"vehicle"`` or ``"wall"``); ``sees``: what is seen now and by how much it misses (a phrase);
    ``option``: the command-line option setting the bound (named in the messages; None: derived);
    ``rate``: vehicle seconds per wall second now (vehicle-clock bounds); ``announce``: print the
    start and progress lines (False only for waits bounded below ``EVERY_S`` wall seconds, such as a
    command's echo: their time-out is still reported).
    """

    what: str
    bound_s: float
    clock: str = "wall"
    sees: Callable[[], str] = lambda: ""
    option: str | None = None
    rate: Callable[[], float] = lambda: 1.0
    announce: bool = True

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"Wait.clock = {self.clock!r}, expected one of {CLOCKS}")
        if not self.bound_s >= 0:
            raise ValueError(f"Wait.bound_s = {self.bound_s!r}, expected >= 0 s")

    def bound_text(self) -> str:
        via = f", {self.option}" if self.option else ""
        bound = f"{self.bound_s:.0f}" if self.bound_s >= 10 else f"{self.bound_s:.3g}"
        return f"{bound} s of {self.clock} time{via}"


class Waiting:
    """An open :class:`Wait` on a :class:`WaitBoard`: call :meth:`tick` between steps, :meth:`close` when done."""

    def __init__(self, board: WaitBoard, wait: Wait):
        self.board = board
        self.wait = wait
        now = board.clock()
        self.started = now
        self._last_tick = now
        self._last_line = now
        self.elapsed_s = 0.0  # on the wait's own clock
        self.closed = False
        if wait.announce:
            board.say(f"waiting for {wait.what} (up to {wait.bound_text()}): {self._sees()}")

    def _sees(self) -> str:
        try:
            text = self.wait.sees()
        except Exception as exc:  # a description never breaks a wait
            text = f"({type(exc).__name__}: {exc})"
        return text or "nothing yet"

    def tick(self) -> None:
        """Advance the elapsed time; a progress line when due; :class:`WaitTimeout` past the bound."""
        if self.board.abort is not None and self.board.abort.is_set():
            self.closed = True
            raise WaitAborted(self.wait.what)
        now = self.board.clock()
        dt = max(0.0, now - self._last_tick)
        self._last_tick = now
        if self.wait.clock == "vehicle":
            try:
                rate = float(self.wait.rate())
            except Exception:
                rate = 1.0
            dt *= rate if rate > 0 else 1.0
        self.elapsed_s += dt
        if self.elapsed_s > self.wait.bound_s:
            self.closed = True
            raise WaitTimeout(self.board.timeout_message(self.wait, self._sees()))
        if self.wait.announce and now - self._last_line >= self.board.every_s:
            self._last_line = now
            self.board.say(f"still waiting for {self.wait.what}: {self.elapsed_s:.0f} of {self.wait.bound_text()}; "
                           f"{self._sees()}")

    def close(self) -> None:
        self.closed = True


class WaitBoard:
    """Runs :class:`Wait` s: prints through ``say``, names ``states()`` on a time-out (see the module docstring).

    ``abort``: an event that ends every open wait with :class:`WaitAborted`; ``clock`` / ``sleep``:
    wall seconds (``time.monotonic`` / ``time.sleep`` unless a test gives its own).
    """

    def __init__(self, say: Callable[[str], None], states: Callable[[], str] = lambda: "", *,
                 abort: threading.Event | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, every_s: float = EVERY_S):
        self.say = say
        self.states = states
        self.abort = abort
        self.clock = clock
        self.sleep = sleep
        self.every_s = every_s

    def timeout_message(self, wait: Wait, seen: str) -> str:
        try:
            states = self.states()
        except Exception as exc:
            states = f"({type(exc).__name__}: {exc})"
        text = f"gave up waiting for {wait.what} after {wait.bound_text()}: {seen}"
        return text + (f"; vehicles: {states}" if states else "")

    def open(self, wait: Wait) -> Waiting:
        """Start ``wait`` (its first line said): the caller ticks it."""
        return Waiting(self, wait)

    def wait(self, wait: Wait, done: Callable[[], bool], *, poll_s: float = 0.05) -> float:
        """Block until ``done()``; elapsed seconds on the wait's clock.  :class:`WaitTimeout` past the bound.

        A wait already over (``done()`` at once) is no wait: nothing is said.
        """
        if done():
            return 0.0
        handle = self.open(wait)
        while not done():
            handle.tick()
            self.sleep(poll_s)
        handle.close()
        return handle.elapsed_s
