"""The wall-clock loop of a served vehicle or fleet, and its heartbeat floor, written once.

:class:`ClockedLoop` is what :class:`fcu.mavlink.server.MavlinkServer` (one vehicle) and
:class:`fcu.mavlink.fleet.FleetServer` (many on one clock) share: ``run`` keeps the
simulated clock on the wall clock times a speed, flying whole 1 ms ticks up to the next
10 ms slot end at a time and handling messages between them and while it waits (at most a
millisecond at a time); ``keep_alive`` is the lock-step caller's heartbeat floor, a thread
that sends a heartbeat on every link whenever a wall-clock second passed without one.
Each subclass says how it flies, receives, waits and sends that floor.
"""

from __future__ import annotations

import threading
import time

from ..vehicle.simvehicle import DT_S

#: how often (wall-clock s) the loop and the keep-alive thread look at the heartbeat floor
FLOOR_CHECK_S = 0.1


class ClockedLoop:
    """The shared loop; a subclass provides the hooks below and sets ``_stopping``,
    ``_keepalive`` and ``lock`` in its constructor (:meth:`_init_loop`)."""

    lock: threading.RLock  # lock-step callers and the keep-alive thread

    def _init_loop(self) -> None:
        self.lock = threading.RLock()
        self._stopping = False
        self._keepalive: threading.Thread | None = None

    # -- the hooks --------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        raise NotImplementedError

    def _ticks_to_slot_end(self) -> int:
        raise NotImplementedError

    def _fly(self, ticks: int) -> None:
        """Fly ``ticks`` (never past the next 10 ms slot end) and do the work of the slots that ended."""
        raise NotImplementedError

    def poll(self) -> int:
        """Handle what has arrived, without waiting."""
        raise NotImplementedError

    def _wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for a message, handling what arrives."""
        raise NotImplementedError

    def _set_speed(self, speed: float) -> None:
        raise NotImplementedError

    def heartbeat_floor(self, now: float) -> None:
        """A heartbeat on each link that went a wall-clock second (``now``, monotonic) without one."""
        raise NotImplementedError

    # -- the loop ---------------------------------------------------------------------
    def run(self, speed: float = 1.0, duration_s: float | None = None, wall0: float | None = None) -> None:
        """Real time (speed 1) or scaled (speed K): the simulated clock follows the wall
        clock times ``speed``; messages are handled within a millisecond. ``wall0``: the
        ``time.monotonic()`` instant the clock starts from (now if None; later: waited for),
        so that fleets served by several processes keep one simulated time."""
        if wall0 is None:
            wall0 = time.monotonic()
        else:
            time.sleep(max(0.0, wall0 - time.monotonic()))
        sim0 = self.t_s
        self._set_speed(speed)
        last_floor = -float("inf")
        while not self._stopping:
            now = time.monotonic()
            goal = sim0 + speed * (now - wall0)
            if duration_s is not None and goal >= sim0 + duration_s:
                break
            while self.t_s + 0.5 * DT_S < goal and not self._stopping:
                # whole ticks, never past a 10 ms boundary, where streams and state rows fall due
                self._fly(max(1, min(self._ticks_to_slot_end(), int((goal - self.t_s) / DT_S))))
                self.poll()
            if now - last_floor >= FLOOR_CHECK_S:  # the 1 Hz wall-clock heartbeat floor
                last_floor = now
                self.heartbeat_floor(now)
            self._wait(max(0.0, min(0.001, (self.t_s + DT_S - goal) / speed)))

    def keep_alive(self) -> None:
        """For lock-step use: a thread that keeps the heartbeat floor (the simulation may be
        paused between steps), so that ground tools do not declare the link lost."""
        if self._keepalive is not None:
            return

        def beat() -> None:
            while not self._stopping:
                with self.lock:
                    self.heartbeat_floor(time.monotonic())
                time.sleep(FLOOR_CHECK_S)

        self._keepalive = threading.Thread(target=beat, name="heartbeat-floor", daemon=True)
        self._keepalive.start()

    def stop(self) -> None:
        self._stopping = True

    def _end_loop(self) -> None:
        """Stop, and let the keep-alive thread end."""
        self._stopping = True
        if self._keepalive is not None:
            self._keepalive.join(timeout=1.0)
