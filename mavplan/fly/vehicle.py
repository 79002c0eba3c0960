"""One vehicle in flight: its link, what it reports (on its own clock) and the commands sent to it.

Time: every position carries the vehicle's ``time_boot_ms`` (GLOBAL_POSITION_INT),
the clock its autopilot flies by.  A SITL at speed-up S runs S times faster than
the wall clock, and every instance boots at its own moment, so the fleet is put
on one timeline by :class:`BootClock`: a fit of each vehicle's boot time against
the local monotonic clock (rate and offset), from which a common instant can be
expressed in every vehicle's own boot time.  Speeds and the plan's clock are
always measured in the vehicle's seconds, never in wall seconds.

A reader thread consumes the vehicle's messages (from the shared
:class:`~mavplan.link.client.Link`), updates :class:`Telemetry`, hands
COMMAND_ACK / PARAM_VALUE to waiting callers, and writes everything to the
vehicle's ``.tlog`` (with the commands we send, through the link's send hook).

Heights: a position is put in the plan's ENU frame (around the scenario
origin).  For a mission in a relative-altitude frame (the builder's
``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``: every height above the vehicle's home)
its height is the *plan's* home altitude plus the vehicle's
``GLOBAL_POSITION_INT.relative_alt``, i.e. where the vehicle would be if its
home were at the plan's home: the frame the mission is flown in.  A home
altitude 10-30 m off the plan's (GPS altitude, geoid against ellipsoid, the
terrain model behind the plan) then changes nothing in how the hold,
cross-track, clock error and separation are judged.  Missions in an absolute
frame keep the reported AMSL altitude (``GLOBAL_POSITION_INT.alt``).
"""

from __future__ import annotations

import math
import queue
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavplan.fly.firmware import Autopilot, Command
from mavplan.fly.plan import UavPlan
from mavplan.geodesy import GeodeticOrigin, geodetic_to_enu
from mavplan.link.connection import mavlink
from mavplan.mission.builder import BuiltMission

#: Mission item frames whose heights are above the vehicle's home.
RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


def relative_heights(mission: BuiltMission) -> bool:
    """True when the mission's positional items from its hold on give heights above home (a relative-altitude frame).

    (ArduPilot's item 0, the home, is in MAV_FRAME_GLOBAL_INT and is not flown.)
    """
    frames = {it.frame for it in mission.plan.mission if it.is_global and it.seq >= mission.release.hold_seq}
    return bool(frames) and frames <= RELATIVE_FRAMES


#: BootClock refits at most this often (wall s); between fits ``boot_at`` runs on at the fitted rate.
FIT_EVERY_S = 0.25
#: Fewest reports BootClock fits its rate on, and takes its offset from (whatever their wall span).
MIN_RATE_REPORTS, MIN_OFFSET_REPORTS = 10, 5


def _newest(reports: np.ndarray, window_s: float, at_least: int) -> np.ndarray:
    """The rows (wall s, boot s) of the last ``window_s`` wall seconds, and never fewer than ``at_least``."""
    since = reports[-1, 0] - window_s
    n = max(int(np.count_nonzero(reports[:, 0] >= since)), at_least)
    return reports[-n:]


#: Wall seconds of silence after which a vehicle's clock fit no longer counts as measured (its pace since is
#: not known: Vehicle.now_boot_s, sync.followed_t0, sync.silent_pace).
CLOCK_FRESH_S = 2.0


class BootClock:
    """Vehicle boot time (s) against the local monotonic clock: ``boot = rate * wall + offset``.

    The rate is fitted by least squares over the reports of the last
    ``rate_window_s`` wall seconds; the offset takes the *largest* residual
    over the last ``offset_window_s`` (the report that travelled fastest),
    since link latency only ever makes a message look older.  ``rate`` is the
    vehicle's speed-up against the wall (1 for a real vehicle, about S for a
    SITL at speed-up S).  Each takes at least :data:`MIN_RATE_REPORTS` and
    :data:`MIN_OFFSET_REPORTS` reports (a real vehicle reporting at 2 Hz).

    The windows are short because a simulator's pace moves with the machine's
    load (PX4 SIH at factor 3 on a loaded 2-core machine: 2.9, then 1.0-1.9
    vehicle s per wall s in 10-s windows), and ``boot_at(now)`` is what the
    start's instant, the releases and the timed holds are read from.  A line
    fitted over 20 s and put through its highest residual over those 20 s lies
    above a clock that has just slowed by ``(fit rate - pace) * seconds since``.
    Replayed over 31 recorded SITL tlogs, 22 of them PX4 (``bench/clock_replay.py``), that
    was 6.1 vehicle s off at the 99th percentile and 13.4 at worst, against 0.65
    and 5.3 with these windows; a CI flight's PX4 crossed its start 7.6 s off the
    t0 fly had read off it.  Over all 892 recorded tlogs (SITL and mock): 99th
    percentile 4.5 -> 0.44 s, mean 0.24 -> 0.07 s.  What the short windows cost
    a real vehicle (its pace 1 and steady) is the latency of the fastest of its
    last few reports instead of the fastest of 20 s.
    ``window_s`` (20 s) is kept for :meth:`pace_change`, which compares its halves.
    """

    def __init__(self, window_s: float = 20.0, rate_window_s: float = 6.0, offset_window_s: float = 1.0):
        self.window_s = window_s
        self.rate_window_s = min(rate_window_s, window_s)
        self.offset_window_s = min(offset_window_s, self.rate_window_s)
        self._samples: deque[tuple[float, float]] = deque()
        self.rate = 1.0
        self.offset = 0.0
        self._last_fit = -math.inf

    def add(self, wall: float, boot_s: float) -> None:
        if self._samples and boot_s < self._samples[-1][1] - 1.0:
            self._samples.clear()  # the vehicle rebooted
        self._samples.append((wall, boot_s))
        while self._samples and self._samples[0][0] < wall - self.window_s:
            self._samples.popleft()
        if wall - self._last_fit >= FIT_EVERY_S:
            self._fit()
            self._last_fit = wall

    def _fit(self) -> None:
        if len(self._samples) < 2:
            if self._samples:
                w, b = self._samples[-1]
                self.offset = b - self.rate * w
            return
        a = np.array(self._samples)
        recent = _newest(a, self.rate_window_s, MIN_RATE_REPORTS)
        if recent[-1, 0] - recent[0, 0] > 2.0:
            rate = float(np.polyfit(recent[:, 0], recent[:, 1], 1)[0])
            if 0.05 < rate < 100:
                self.rate = rate
        newest = _newest(a, self.offset_window_s, MIN_OFFSET_REPORTS)
        self.offset = float(np.max(newest[:, 1] - self.rate * newest[:, 0]))

    @property
    def ready(self) -> bool:
        return len(self._samples) >= 10 and self._samples[-1][0] - self._samples[0][0] > 3.0

    def pace_change(self) -> float | None:
        """How much the vehicle's pace changed over the fit's window: the rate over its newer half against
        the rate over its older half, less 1 (0.1: 10 % faster now).  None until each half holds 5 reports
        over 3 wall seconds.

        About 0 for a real vehicle (one second per second) and for a simulator that keeps its speed-up.
        A simulator catching up with its speed-up after a loaded boot moves it: PX4 SIH at factor 4 beside
        an ArduPlane SITL ran 2.9 vehicle s per wall s when its hold was measured and 3.8 some 16 wall s
        later, so an instant chosen on the first pace came 36 vehicle s off on its clock.
        """
        if len(self._samples) < 10:
            return None
        a = np.array(self._samples)
        mid = 0.5 * (a[0, 0] + a[-1, 0])
        halves = (a[a[:, 0] < mid], a[a[:, 0] >= mid])
        if any(len(h) < 5 or h[-1, 0] - h[0, 0] < 3.0 for h in halves):
            return None
        old, new = (float(np.polyfit(h[:, 0] - mid, h[:, 1], 1)[0]) for h in halves)
        return new / old - 1.0 if old > 0 else None

    def boot_at(self, wall: float) -> float:
        """The vehicle's boot time (s) at local monotonic time ``wall``."""
        return self.rate * wall + self.offset

    def wall_at(self, boot_s: float) -> float:
        return (boot_s - self.offset) / self.rate


@dataclass(frozen=True)
class Coast:
    """A silent vehicle's clock from ``wall`` (monotonic s) on: ``boot_s`` then, ``rate`` vehicle s per wall s."""

    wall: float
    boot_s: float
    rate: float

    def at(self, wall: float) -> float:
        return self.boot_s + max(0.0, wall - self.wall) * self.rate


@dataclass
class Sample:
    """One position report, in the vehicle's time (s since its boot) and ENU metres."""

    boot_s: float
    wall: float
    enu: np.ndarray
    vel_enu: np.ndarray
    airspeed: float
    seq: int
    commanded_airspeed: float | None
    heading_deg: float | None = None  # VFR_HUD's, the latest before this report (the nose, not the course)


@dataclass
class Telemetry:
    """The latest of what the vehicle said (None: not heard yet)."""

    boot_s: float | None = None
    enu: np.ndarray | None = None
    vel_enu: np.ndarray | None = None
    alt_rel_m: float | None = None  # GLOBAL_POSITION_INT.relative_alt: height above the vehicle's home (m)
    alt_amsl_m: float | None = None  # GLOBAL_POSITION_INT.alt (m)
    airspeed: float | None = None
    groundspeed: float | None = None
    heading_deg: float | None = None
    armed: bool = False
    mode: str = "?"
    mode_since_boot_s: float | None = None  # vehicle s of the first report in ``mode`` (the last position's time)
    system_status: int | None = None
    vehicle_type: int | None = None
    autopilot: int | None = None
    seq: int | None = None
    gps_fix: int | None = None
    satellites: int | None = None
    home_enu: np.ndarray | None = None
    home_lla: tuple[float, float, float] | None = None
    xtrack_m: float | None = None
    last_heard_wall: float | None = None
    last_position_wall: float | None = None
    messages: int = 0
    wind_ne: tuple[float, float] | None = None  # the firmware's wind estimate, m/s the air moves toward (east, north)
    unix_minus_boot_s: float | None = None  # SYSTEM_TIME: the vehicle's Unix (GPS) time minus its boot time, s
    named: dict[str, float] = field(default_factory=dict)  # NAMED_VALUE_FLOAT: the latest value of each name


@dataclass
class Event:
    """Something worth a line in flight.json: a command sent, a refusal, a state change, a status text."""

    wall: float
    boot_s: float | None
    kind: str
    text: str


class CommandFailed(Exception):
    """A command was refused (its MAV_RESULT name in the message) or never acknowledged."""


class Vehicle:
    """One UAV of the fleet on its link (see the module docstring)."""

    def __init__(self, plan: UavPlan, link, autopilot: Autopilot, origin: GeodeticOrigin, *, sysid: int, compid: int,
                 tlog=None):
        self.plan = plan
        self.name = plan.name
        self.link = link
        self.autopilot = autopilot
        self.origin = origin
        #: heights above the vehicle's home, put on the plan's home altitude (the module docstring)
        self.relative_heights = relative_heights(plan.mission)
        home = plan.mission.plan.home_lat_lon_alt
        self.plan_home_alt_m = float(home[2]) if home is not None else float(origin.height_m + plan.home_enu[2])
        self.sysid = sysid
        self.compid = compid
        self.tlog = tlog
        self.telemetry = Telemetry()
        self.clock = BootClock()
        self.samples: list[Sample] = []
        self.events: list[Event] = []
        self.status_texts: deque[str] = deque(maxlen=20)
        #: the firmware's wind reports: (boot s, east m/s, north m/s the air moves toward, message name)
        self.wind_reports: list[tuple[float, float, float, str]] = []
        self.state = "connected"
        self.commanded_airspeed: float | None = None
        self._coast: Coast | None = None  # the clock while out of contact (coast, now_boot_s); None: the fit's
        self._acks: queue.Queue = queue.Queue()
        self._params: queue.Queue = queue.Queue()
        self._queue = link.subscribe(sysid)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"vehicle {self.name}", daemon=True)
        self._thread.start()

    # -- lifecycle

    def close(self) -> None:
        self._stop.set()
        self._queue.put(None)
        self._thread.join(timeout=2.0)
        self.link.unsubscribe(self._queue)

    def log(self, kind: str, text: str) -> None:
        self.events.append(Event(time.monotonic(), self.telemetry.boot_s, kind, text))

    def set_state(self, state: str) -> None:
        if state != self.state:
            self.log("state", f"{self.state} -> {state}")
            self.state = state

    # -- time

    @property
    def coast_rate(self) -> float | None:
        """The pace its clock coasts at while out of contact (vehicle s per wall s); None: the fit's."""
        return self._coast.rate if self._coast is not None else None

    def coast(self, rate: float | None, now: float | None = None) -> None:
        """While out of contact: count its clock on at ``rate`` from ``now`` (monotonic s); None: back to the fit.

        Fly sets the heard vehicles' pace (:func:`mavplan.fly.sync.silent_pace`) at every safety tick.  The
        clock is counted piece by piece, so a new pace changes only the time to come: one rate times the
        whole silence once took a PX4 SIH 150 wall s at about 0.5 as 150 s at 2.5, the heard one's pace when
        the load lifted, and fly made the fleet safe while the silent UAV still held.
        """
        if rate is None:
            self._coast = None
            return
        now = time.monotonic() if now is None else now
        if self._coast is None:
            last = self.telemetry.last_heard_wall
            start = min(now, last + CLOCK_FRESH_S) if last is not None else now
            self._coast = Coast(start, self.clock.boot_at(start), rate)
        else:
            self._coast = Coast(now, self._coast.at(now), rate)

    def now_boot_s(self, now: float | None = None) -> float:
        """The vehicle's boot time (s) at ``now`` (monotonic s, default: now), from the fitted clock; the last
        report's if the fit is not ready.

        Out of contact for over CLOCK_FRESH_S, the fit says nothing of the vehicle's pace since: from then
        on the clock runs at the paces :meth:`coast` set, continuous with the fit.
        """
        if not self.clock.ready:
            return self.telemetry.boot_s or 0.0
        now = time.monotonic() if now is None else now
        if self._coast is None or self.telemetry.last_heard_wall is None or self.clock_measured(now):
            return self.clock.boot_at(now)
        return self._coast.at(now)

    def wait_boot(self, seconds: float, stop: threading.Event | None = None) -> None:
        """Sleep ``seconds`` of the vehicle's time (wall seconds / speed-up)."""
        wall = seconds / max(self.clock.rate, 1e-3)
        (stop or self._stop).wait(wall)

    # -- reading

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._queue.get()
            if msg is None:
                continue
            if self.tlog is not None:
                self.tlog.write(msg)
            try:
                self._handle(msg)
            except Exception as exc:  # pragma: no cover - a malformed message must not stop the reader
                self.log("error", f"reading {msg.get_type()}: {exc}")

    def _handle(self, msg) -> None:
        t = self.telemetry
        wall = time.monotonic()
        kind = msg.get_type()
        if msg.get_srcComponent() != self.compid and kind not in ("STATUSTEXT",):
            return
        t.last_heard_wall = wall
        t.messages += 1
        if kind == "GLOBAL_POSITION_INT":
            boot = msg.time_boot_ms / 1000.0
            if (msg.lat == 0 and msg.lon == 0) or (t.gps_fix or 0) < 3:
                # no position before the first 3-D fix: ArduPlane SITL reports made-up positions thousands of
                # kilometres away (and 10,000 km down) in its first seconds, before its GPS and EKF are up
                return
            self.clock.add(wall, boot)
            alt = self.height_amsl(msg.alt * 1e-3, msg.relative_alt * 1e-3)
            e, n, u = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, alt, self.origin)
            enu = np.array([float(e), float(n), float(u)])
            vel = np.array([msg.vy, msg.vx, -msg.vz]) / 100.0
            t.boot_s, t.enu, t.vel_enu, t.alt_rel_m = boot, enu, vel, msg.relative_alt * 1e-3
            t.alt_amsl_m = msg.alt * 1e-3
            t.last_position_wall = wall
            self.samples.append(Sample(boot, wall, enu, vel, t.airspeed if t.airspeed is not None else math.nan,
                                       t.seq if t.seq is not None else -1, self.commanded_airspeed, t.heading_deg))
        elif kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                return
            t.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = self.autopilot.mode_name(msg.custom_mode, msg.base_mode)
            if mode != t.mode:
                t.mode, t.mode_since_boot_s = mode, t.boot_s
            t.system_status = msg.system_status
            t.vehicle_type = msg.type
            t.autopilot = msg.autopilot
        elif kind == "VFR_HUD":
            t.airspeed, t.groundspeed, t.heading_deg = float(msg.airspeed), float(msg.groundspeed), float(msg.heading)
        elif kind == "WIND":  # ArduPilot: speed m/s, direction it comes FROM (deg)
            d = math.radians(float(msg.direction))
            self._wind(-float(msg.speed) * math.sin(d), -float(msg.speed) * math.cos(d), kind)
        elif kind == "WIND_COV":  # PX4: wind_x north, wind_y east (m/s toward; NaN: no estimate)
            self._wind(float(msg.wind_y), float(msg.wind_x), kind)
        elif kind == "MISSION_CURRENT":
            t.seq = int(msg.seq)
        elif kind == "NAV_CONTROLLER_OUTPUT":
            t.xtrack_m = float(msg.xtrack_error)
        elif kind == "GPS_RAW_INT":
            t.gps_fix, t.satellites = int(msg.fix_type), int(msg.satellites_visible)
        elif kind == "HOME_POSITION":
            lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
            e, n, u = geodetic_to_enu(lat, lon, alt, self.origin)
            t.home_enu = np.array([float(e), float(n), float(u)])
            t.home_lla = (lat, lon, alt)
        elif kind == "STATUSTEXT":
            text = msg.text.rstrip("\x00")
            self.status_texts.append(text)
            self.log("statustext", text)
        elif kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:  # 0 until the GPS has set the vehicle's clock
                t.unix_minus_boot_s = msg.time_unix_usec / 1e6 - msg.time_boot_ms / 1e3
        elif kind == "NAMED_VALUE_FLOAT":
            name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode().rstrip("\x00")
            if name == "MVP_ST" and t.named.get(name) != float(msg.value):
                self.log("onboard", f"on-board clock keeper state {msg.value:.0f}")
            t.named[name] = float(msg.value)
        elif kind == "COMMAND_ACK":
            self._acks.put(msg)
        elif kind == "PARAM_VALUE":
            self._params.put(msg)

    def _wind(self, east: float, north: float, source: str) -> None:
        if not (math.isfinite(east) and math.isfinite(north)) or self.telemetry.boot_s is None:
            return
        self.telemetry.wind_ne = (east, north)
        self.wind_reports.append((self.telemetry.boot_s, east, north, source))

    def height_amsl(self, alt_m: float, relative_alt_m: float) -> float:
        """The altitude (m) a position is judged at: plan home + relative height, or the AMSL one (absolute frames)."""
        return self.plan_home_alt_m + relative_alt_m if self.relative_heights else alt_m

    @property
    def height_frame(self) -> str:
        """How heights are judged, in words (said in the preflight and the hold wait)."""
        return "above the vehicle's home" if self.relative_heights else "AMSL"

    # -- commands

    def send_command(self, cmd: Command) -> None:
        """Send ``cmd`` as COMMAND_LONG without waiting for its ack."""
        self.link.send("command_long", self.sysid, self.compid, cmd.command, 0, *cmd.params)
        self.log("command", cmd.name or str(cmd.command))

    def command(self, cmd: Command, *, timeout_s: float = 3.0, retries: int = 3) -> int:
        """Send ``cmd`` and wait for its COMMAND_ACK (wall seconds per try); returns the MAV_RESULT.

        Raises :class:`CommandFailed` when no ack comes after ``retries`` re-sends.
        """
        for attempt in range(retries + 1):
            self._drop_queued(self._acks)  # an ack queued before this send answers an earlier command
            self.link.send("command_long", self.sysid, self.compid, cmd.command, attempt, *cmd.params)
            self.log("command", cmd.name or str(cmd.command))
            deadline = time.monotonic() + timeout_s
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    ack = self._acks.get(timeout=remaining)
                except queue.Empty:
                    break
                if ack.command != cmd.command or ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    continue
                if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    self.log("refused", f"{cmd.name}: {result_name(ack.result)}")
                return int(ack.result)
        raise CommandFailed(f"{self.name}: no COMMAND_ACK to {cmd.name or cmd.command} ({retries + 1} tries)")

    def request_streams(self) -> None:
        """SET_MESSAGE_INTERVAL for every stream the adapter names (rates in the vehicle's time)."""
        for msg_id, hz in self.autopilot.stream_rates_hz().items():
            interval = 1e6 / hz if hz > 0 else -1.0  # -1: stop the stream (rate 0 in the adapter's table)
            self.link.send("command_long", self.sysid, self.compid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                           float(msg_id), interval, 0, 0, 0, 0, 0)
        self.link.send("command_long", self.sysid, self.compid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                       float(mavlink.MAVLINK_MSG_ID_HOME_POSITION), 0, 0, 0, 0, 0, 0)

    def read_parameters(self, names: list[str], *, timeout_s: float = 2.0, retries: int = 3) -> dict[str, float]:
        """PARAM_REQUEST_READ each name; the values the vehicle sent back (missing names left out)."""
        wanted = set(names)
        got: dict[str, float] = {}
        for _attempt in range(retries + 1):
            for name in sorted(wanted - set(got)):
                self.link.send("param_request_read", self.sysid, self.compid, name.encode(), -1)
            deadline = time.monotonic() + timeout_s
            while wanted - set(got):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    msg = self._params.get(timeout=remaining)
                except queue.Empty:
                    break
                pid = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
                if pid in wanted:
                    got[pid] = float(msg.param_value)
            if not wanted - set(got):
                break
        return got

    def set_parameter(self, name: str, value: float, *, timeout_s: float = 2.0, retries: int = 3) -> bool:
        """PARAM_SET and wait for the PARAM_VALUE echo (a PX4 INT32 parameter sent and read bit for bit)."""
        as_int = self.autopilot.int_parameter(name)
        wire = struct.unpack("<f", struct.pack("<i", int(round(value))))[0] if as_int else float(value)
        kind = mavlink.MAV_PARAM_TYPE_INT32 if as_int else mavlink.MAV_PARAM_TYPE_REAL32
        for _attempt in range(retries + 1):
            self._drop_queued(self._params)  # an echo queued before this PARAM_SET tells nothing of it
            self.link.send("param_set", self.sysid, self.compid, name.encode(), wire, kind)
            deadline = time.monotonic() + timeout_s
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    msg = self._params.get(timeout=remaining)
                except queue.Empty:
                    break
                pid = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
                got = struct.unpack("<i", struct.pack("<f", msg.param_value))[0] if as_int else msg.param_value
                if pid == name and abs(got - value) <= 1e-3 * max(1.0, abs(value)):
                    self.log("command", f"param {name} = {value:g}")
                    return True
        return False

    @staticmethod
    def _drop_queued(replies: queue.Queue) -> None:
        while True:
            try:
                replies.get_nowait()
            except queue.Empty:
                return

    def change_airspeed(self, airspeed: float) -> None:
        """DO_CHANGE_SPEED (airspeed) without waiting: the clock keeper sends it again if it does not take."""
        self.commanded_airspeed = airspeed
        self.send_command(self.autopilot.change_airspeed(airspeed))

    # -- views

    def silent_for_s(self, now: float | None = None) -> float:
        """Wall seconds since the last message from the vehicle at ``now`` (monotonic s, default: now; inf if
        never heard)."""
        last = self.telemetry.last_heard_wall
        return math.inf if last is None else (time.monotonic() if now is None else now) - last

    def clock_measured(self, now: float | None = None) -> bool:
        """Whether its clock fit reads its pace at ``now``: heard within :data:`CLOCK_FRESH_S` wall seconds."""
        return self.silent_for_s(now) <= CLOCK_FRESH_S

    def describe(self) -> str:
        t = self.telemetry
        armed = "armed" if t.armed else "disarmed"
        seq = f", item {t.seq}" if t.seq is not None else ""
        return f"{self.name}: {self.state} ({t.mode}, {armed}{seq})"


def result_name(code: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(code)
    return entry.name if entry else f"MAV_RESULT({code})"


@dataclass
class FleetClock:
    """The fleet's common timeline in the vehicles' seconds: ``t_u = boot_u - t0_boot[u]``.

    ``t0_boot[name]`` is the boot time of vehicle ``name`` at the plan's t = 0
    (the synchronized start), each on its own clock.
    """

    t0_boot: dict[str, float] = field(default_factory=dict)

    def plan_time(self, vehicle: Vehicle, boot_s: float | None = None) -> float | None:
        if vehicle.name not in self.t0_boot:
            return None
        b = vehicle.now_boot_s() if boot_s is None else boot_s
        return b - self.t0_boot[vehicle.name]
