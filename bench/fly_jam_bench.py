"""Bench: the fleet keeps the plan's clock while a jammer takes the ground link (issue 17's outage cases).

Each flight runs ``mavplan fly`` through the fault relay (mavplan.link.relay.FaultRelay, one per silenced
UAV) with outages on the vehicle's own clock:

* ``a``: 60 s of vehicle time in the middle of the schedule, uav1 only
  (``seq:R+X,+60``, R the release item, X = lead-in time + T/2 - 30 s);
* ``b``: the same for both UAVs;
* ``c``: from before the release to the end, uav1 only: silenced 1 s of vehicle time after fly says it gave
  uav1 its start (ArduPlane: ``uav1: t0 GPS week ...``, t0 on board; PX4: ``start chosen``), so t0 is agreed
  and the release is still ahead; silent until the relay stops.  (An outage from the hold item on, before
  the fleet has chosen t0, was tried first: fly waits to see uav1 holding, gives up after --hold-timeout,
  aborts the fleet and leaves uav1 out of reach in AUTO: there is no start without a t0.)

Backends (``--backend``, comma separated):

* ``mock-ap``: two mock ArduPlanes (mavplan.link.mock_vehicle) running the on-board clock applet under lupa
  (``--lua-script``; ``mavplan fly --onboard-clock``), missions/plane_sitl.yaml;
* ``mock-px4``: two mock PX4s (no scripting: the ground keeper resumes after the outage, the missions fly
  alone during it), missions/px4_sitl.yaml;
* ``arduplane``: real ArduPlane SITL (sitl_tests/harness.py), the applet and the table in each instance's
  scripts/, SCR_ENABLE 1, ``--onboard-clock``; needs MAVPLAN_ARDUPLANE and the SITL lock
  (run the bench under ``flock /tmp/mavplan-sitl.lock``);
* ``px4``: real PX4 SIH (sitl_tests/px4_harness.py), MAVPLAN_PX4, the lock too.

Every figure is from the bench's own recording, not fly's telemetry (which has nothing during an outage):
the mocks' true state (``MockVehicle.flight()``) and the simulators' second port (never through the relay).  The tracks are put on the fleet's
clock as sitl_tests/harness.py ``judge`` does, and judged by mavplan.fly.analysis; the clock error during an
outage is the clock-error series at the plan times inside the relay's own outage records.

PX4 rows are judged against "missions alone": the same backend flown once with ``--no-clock-keeping`` and
no outage (the baseline row); the target is a during-outage clock p95 at most half the baseline's
(whole-flight p95 of the same UAV).

    python bench/fly_jam_bench.py --backend mock-ap,mock-px4 --cases a,b,c [--speedup 10] [--csv rows.csv]
    MAVPLAN_ARDUPLANE=/path/to/arduplane flock /tmp/mavplan-sitl.lock python bench/fly_jam_bench.py --backend arduplane --cases a
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.fly.analysis import clock_error_during, crossing_time, evaluate_fleet  # noqa: E402
from mavplan.fly.onboard import APPLET, TABLE_NAME  # noqa: E402
from mavplan.fly.onboard.table import write_tables  # noqa: E402
from mavplan.fly.plan import FleetPlan, load_fleet_plan  # noqa: E402
from mavplan.fly.px4 import decode_int_parameter  # noqa: E402
from mavplan.geodesy import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu  # noqa: E402
from mavplan.link.connection import mavlink, open_connection  # noqa: E402
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig  # noqa: E402
from mavplan.link.relay import FaultRelay, parse_outage  # noqa: E402
from mavplan.mission.items import Firmware  # noqa: E402
from sitl_tests.harness import run_fly_with_late_outages, schedule_end  # noqa: E402

CASES = {"a": "mid-schedule 60 s, uav1", "b": "mid-schedule 60 s, both", "c": "from t0 given (before the release) to the schedule's end, uav1"}
BACKENDS = ("mock-ap", "mock-px4", "arduplane", "px4")
#: parameters read back after a real flight besides those fly says it restored
WATCHED = {"arduplane": ("SCR_ENABLE", "MVP_ENABLE", "MVP_MODE", "MVP_T0_WK", "FS_GCS_ENABL", "NAVL1_PERIOD"),
           "px4": ("COM_DLL_EXCEPT", "NAV_DLL_ACT")}


@dataclass
class Recorder:
    """A track in the Observer's shape (sitl_tests/harness.py): vehicle boot s, local wall s, ENU m."""

    boot_s: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    enu: list[np.ndarray] = field(default_factory=list)

    def add(self, boot: float, wall: float, e: float, n: float, u: float) -> None:
        if self.boot_s and boot <= self.boot_s[-1]:
            return
        self.boot_s.append(boot)
        self.wall.append(wall)
        self.enu.append(np.array([e, n, u]))

    def track(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.boot_s), np.array(self.enu)


class MockSampler:
    """Samples each flying mock's true state (``flight()``) every ``period_s`` wall seconds."""

    def __init__(self, vehicles, names: list[str], origin: GeodeticOrigin, period_s: float = 0.05):
        self.vehicles, self.names, self.origin, self.period_s = vehicles, names, origin, period_s
        self.rec = {n: Recorder() for n in names}
        #: vehicle s the mock's model lost against its own (wall-driven) boot clock: a stalled mock thread catches
        #: up at most 30 s at once (autopilot.tick), so a longer stall leaves the aircraft behind its own clock
        self.lost_s = {n: 0.0 for n in names}
        self._first: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> MockSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            for v, n in zip(self.vehicles, self.names):
                s = v.flight()
                behind = s.sim_s - float(getattr(v.autopilot, "_sim", s.sim_s))  # boot offset + growth
                self._first.setdefault(n, behind)
                self.lost_s[n] = max(self.lost_s[n], behind - self._first[n])
                if not s.on_ground:
                    e, nn, u = geodetic_to_enu(s.lat, s.lon, s.alt_amsl, self.origin)
                    self.rec[n].add(s.sim_s, time.monotonic(), float(e), float(nn), float(u))
            time.sleep(self.period_s)


class LinkRecorder:
    """GLOBAL_POSITION_INT of one simulator on a MAVLink URL (ArduPlane SITL's second port), like Observer."""

    def __init__(self, url: str, origin: GeodeticOrigin):
        self.url, self.origin, self.rec = url, origin, Recorder()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> LinkRecorder:
        self._conn = open_connection(self.url)
        self._thread.start()
        return self

    def stop(self, close: bool = True) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if close:
            self._conn.close()

    def read_parameters(self, names: list[str]) -> dict[str, float]:
        """``names`` read on this recorder's own socket, then closed: PX4 answers a UDP link's first partner only
        (a new socket to the same port got no answer at all: every read-back was missing)."""
        self.stop(close=False)
        try:
            return _read_params_on(self._conn, names)
        finally:
            self._conn.close()

    def _run(self) -> None:
        conn, last = self._conn, 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last > 2.0:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if len(self.rec.boot_s) < 5:
                    conn.mav.command_long_send(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5, 0, 0, 0, 0, 0)
                last = now
            m = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.2)
            if m is None or (m.lat == 0 and m.lon == 0):
                continue
            e, n, u = geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, self.origin)
            self.rec.add(m.time_boot_ms / 1000.0, time.monotonic(), float(e), float(n), float(u))


def local_wall_at(boot_q: float, boot: np.ndarray, wall: np.ndarray, half_window_s: float = 10.0) -> tuple[float, float]:
    """(wall s, vehicle s per wall s) at vehicle time ``boot_q``: a line through the reports within 10 s of it."""
    sel = np.abs(boot - boot_q) <= half_window_s
    if sel.sum() < 3:
        sel = np.argsort(np.abs(boot - boot_q))[:3]
    rate, b0 = np.polyfit(wall[sel], boot[sel], 1)
    return float((boot_q - b0) / rate), float(rate)


def judge(fleet: FleetPlan, recs: dict[str, Recorder]) -> tuple[dict, dict[str, float]]:
    """As sitl_tests/harness.py ``judge``, also returning each UAV's boot time (s) at the fleet's t0."""
    passes_wall, rates, raw = {}, {}, {}
    for u in fleet.uavs:
        boot, pos = recs[u.name].track()
        wall = np.array(recs[u.name].wall)
        q = u.trajectory
        b_pass = crossing_time(boot, pos, q[0], q[1] - q[0]) if len(boot) > 1 else None
        if b_pass is None:
            raise AssertionError(f"{u.name} never passed its start point")
        passes_wall[u.name], rates[u.name] = local_wall_at(b_pass, boot, wall)
        raw[u.name] = (boot, pos, b_pass)
    w0 = float(np.mean(list(passes_wall.values())))
    b0s, tracks = {}, {}
    for name, (boot, pos, b_pass) in raw.items():
        b0s[name] = b_pass - (passes_wall[name] - w0) * rates[name]
        tracks[name] = (boot - b0s[name], pos)
    ev = evaluate_fleet(fleet, tracks)
    ev.pop("flown")
    rate = float(np.mean(list(rates.values())))
    ev["start_spread_s"] = (max(passes_wall.values()) - min(passes_wall.values())) * rate
    return ev, b0s


def outage_specs(fleet: FleetPlan, case: str) -> dict[str, str]:
    """The relay's outage per silenced UAV (parse_outage syntax), on that UAV's own mission items."""
    out = {}
    for i, u in enumerate(fleet.uavs):
        if case in ("a", "c") and i > 0:
            continue
        rel = u.mission.release
        if case == "c":
            out[u.name] = LATE
        else:
            start = max(rel.release_to_start_s + u.horizon_s / 2 - 30.0, 5.0)
            out[u.name] = f"seq:{rel.release_seq}+{start:.0f},+60"
    return out


@dataclass
class Flight:
    ev: dict
    b0: dict[str, float]
    report: dict | None
    stdout: str
    returncode: int
    records: dict[str, list]  # uav -> the relay's OutageRecords
    params_left: dict[str, dict[str, tuple[float, float]]]  # uav -> name -> (before, after)
    lost_s: float | None = None  # mocks: the most vehicle time a mock's model fell behind its own clock (stalls)


def _fly_cmd(plan: Path, links: dict[str, str], out: Path, extra: list[str]) -> list[str]:
    cmd = [sys.executable, "-m", "mavplan", "fly", str(plan), "--no-live", "--no-figures", "-o", str(out)]
    for name, url in links.items():
        cmd += ["--link", f"{name}={url}"]
    return cmd + extra


#: case c's outage starts at run time: once fly says it gave the UAV its start (ArduPlane: t0 on board; PX4: the
#: fleet's start chosen), i.e. after t0 is agreed and before the release; silent from then to the end of the
#: UAV's schedule (its last timed item + 5 s of its time): the link then comes back, so fly can restore its
#: parameters (a link that never comes back leaves them, and the vehicle out of reach)
LATE = "late"


def _late_trigger(name: str, onboard: bool, timed_hold: bool = False) -> str:
    """The line of fly's after which case c silences ``name``: t0 given on board (ArduPlane), its timed hold set
    (PX4 with --timed-hold), else the fleet's start chosen."""
    if onboard:
        return f"{name}: t0 GPS week"
    return f"{name}: timed hold set" if timed_hold else "start chosen: t0"


def _report(out: Path) -> dict | None:
    p = out / "flight.json"
    return json.loads(p.read_text()) if p.exists() else None


def _scripts(fleet: FleetPlan, work: Path) -> list[Path]:
    """One scripts/ directory per UAV holding the applet and that UAV's table; returns the applets' paths."""
    tables = write_tables(fleet, work / "tables")
    paths = []
    for u, table in zip(fleet.uavs, tables):
        d = work / f"{u.name}_scripts"
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy(APPLET, d / APPLET.name)
        shutil.copy(table, d / TABLE_NAME)
        paths.append(d / APPLET.name)
    return paths


def fly_mock(plan: Path, fleet: FleetPlan, backend: str, specs: dict[str, str], extra: list[str], speedup: float,
             work: Path) -> Flight:
    """Two mocks, a relay in front of each silenced one, ``mavplan fly`` on them; the mocks' truth recorded."""
    ap = backend == "mock-ap"
    scripts = _scripts(fleet, work) if ap else [None] * len(fleet.uavs)
    cfgs = [MockVehicleConfig(sysid=u.link.sysid or i + 1, fly=True, speedup=speedup,  # type: ignore[union-attr]
                              boot_offset_s=37.0 * i, home=u.mission.plan.home_lat_lon_alt,
                              firmware=Firmware.ARDUPILOT if ap else Firmware.PX4,
                              lua_script=None if s is None else str(s))
            for i, (u, s) in enumerate(zip(fleet.uavs, scripts))]
    names = [u.name for u in fleet.uavs]
    with MockFleet(cfgs) as mocks:
        time.sleep(1.0)  # the applet has added its MVP_ parameters
        before = [{k: v.autopilot.params[k] for k in v.autopilot.params.names} for v in mocks.vehicles]
        relays = {n: FaultRelay(url, outages=[] if specs[n] == LATE else [parse_outage(specs[n])], name=n).start()
                  for n, url in zip(names, mocks.urls) if n in specs}
        late = {n: (_late_trigger(n, ap, "--timed-hold" in extra), schedule_end(fleet, n)) for n in specs
                if specs[n] == LATE}
        sampler = MockSampler(mocks.vehicles, names, fleet.origin).start()
        try:
            links = {n: relays[n].url if n in relays else url for n, url in zip(names, mocks.urls)}
            rc, stdout = run_fly_with_late_outages(_fly_cmd(plan, links, work / "flight", extra), 900, relays, late)
            (work / "fly.log").write_text(stdout)
        finally:
            sampler.stop()
            records = {n: r.records() for n, r in relays.items()}
            for r in relays.values():
                r.stop()
        after = [{k: v.autopilot.params[k] for k in v.autopilot.params.names} for v in mocks.vehicles]
    # SIM_* (the simulated wind of --wind) is the bench's own setting of the world, not a flight parameter
    left = {n: {k: (b.get(k, math.nan), a[k]) for k in a if k in b and a[k] != b[k] and not k.startswith("SIM_")}
            for n, b, a in zip(names, before, after)}
    ev, b0 = judge(fleet, sampler.rec)
    return Flight(ev, b0, _report(work / "flight"), stdout, rc, records, left, max(sampler.lost_s.values()))


_RESTORED = re.compile(r"^\s*(\S+): (\w+) restored to (\S+)")


def _read_params(url: str, names: list[str], timeout_s: float = 5.0, list_timeout_s: float = 30.0) -> dict[str, float]:
    """:func:`_read_params_on` a new connection to ``url`` (ArduPilot answers any partner), closed after."""
    conn = open_connection(url)
    try:
        return _read_params_on(conn, names, timeout_s, list_timeout_s)
    finally:
        conn.close()


def _read_params_on(conn, names: list[str], timeout_s: float = 5.0, list_timeout_s: float = 30.0) -> dict[str, float]:
    """Read ``names`` one by one (PARAM_REQUEST_READ), each waited for up to ``timeout_s``; then, for any still
    unanswered, the whole list (PARAM_REQUEST_LIST, up to ``list_timeout_s``).  Missing names are left out."""
    got: dict[str, float] = {}

    bytewise = False  # PX4 sends an integer parameter's bits in the float (ArduPilot its value)

    def take(m) -> None:
        pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        integer = m.param_type in (1, 2, 3, 4, 5, 6)  # MAV_PARAM_TYPE_UINT8 .. INT32
        got[pid.rstrip("\x00")] = float(decode_int_parameter(m.param_value)) if bytewise and integer else float(m.param_value)

    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # a udpout peer hears us first
    hb = conn.wait_heartbeat(timeout=10)
    bytewise = hb is not None and hb.autopilot == 12  # MAV_AUTOPILOT_PX4
    system, component = conn.target_system, 1  # the autopilot, whichever component's heartbeat came first
    for name in names:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and name not in got:
            conn.mav.param_request_read_send(system, component, name.encode(), -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is not None:
                take(m)
    if any(n not in got for n in names):
        conn.mav.param_request_list_send(system, component)
        deadline = time.monotonic() + list_timeout_s
        while time.monotonic() < deadline and any(n not in got for n in names):
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is not None:
                take(m)
    return got


def fly_sitl(plan: Path, fleet: FleetPlan, backend: str, specs: dict[str, str], extra: list[str], speedup: int,
             work: Path) -> Flight:
    """Real simulators (ArduPlane or PX4 SIH) with relays; parameters read back after the flight."""
    from sitl_tests import harness, px4_harness

    names = [u.name for u in fleet.uavs]
    if backend == "arduplane":
        paths = harness.arduplane_paths()
        if paths is None:
            raise AssertionError("MAVPLAN_ARDUPLANE is not set")
        homes = []
        for u in fleet.uavs:
            lat, lon, h = enu_to_geodetic(*u.home_enu, fleet.origin)
            homes.append((float(lat), float(lon), float(h)))
        scripts = [{APPLET.name: s, TABLE_NAME: s.parent / TABLE_NAME} for s in _scripts(fleet, work)]
        instances = harness.start_instances(paths[0], paths[1], work / "sitl", homes, speedup=speedup,
                                            params={"SCR_ENABLE": 1}, scripts=scripts)
        stop = harness.stop_instances
        urls = [i.url for i in instances]
    else:
        root = px4_harness.px4_root()
        if root is None:
            raise AssertionError("MAVPLAN_PX4 is not set")
        homes2 = [tuple(float(x) for x in enu_to_geodetic(*u.home_enu, fleet.origin)[:2]) for u in fleet.uavs]
        instances = px4_harness.start_px4_instances(root, work / "sitl", homes2, speed_factor=speedup)
        stop = px4_harness.stop_px4_instances
        urls = [i.url for i in instances]
    rec_urls = [i.observer_url for i in instances]  # each simulator's second link: not through the relay
    relays: dict[str, FaultRelay] = {}
    recorders: dict[str, LinkRecorder] = {}
    try:
        relays = {n: FaultRelay(url, outages=[] if specs[n] == LATE else [parse_outage(specs[n])], name=n).start()
                  for n, url in zip(names, urls) if n in specs}
        late = {n: (_late_trigger(n, backend == "arduplane", "--timed-hold" in extra), schedule_end(fleet, n))
                for n in specs if specs[n] == LATE}
        links = {n: relays[n].url if n in relays else url for n, url in zip(names, urls)}

        def start_recorders() -> None:
            time.sleep(3.0)  # ArduPlane SITL starts once fly holds SERIAL0; the recorder joins on SERIAL1
            for n, ru in zip(names, rec_urls):
                recorders[n] = LinkRecorder(ru, fleet.origin).start()

        starter = threading.Thread(target=start_recorders, daemon=True)
        starter.start()
        rc, stdout = run_fly_with_late_outages(_fly_cmd(plan, links, work / "flight", extra), 1200, relays, late)
        starter.join(timeout=10.0)
        (work / "fly.log").write_text(stdout)
        for r in recorders.values():
            r.stop(close=False)  # (their sockets read the parameters back below)
        records = {n: r.records() for n, r in relays.items()}
        for r in relays.values():
            r.stop()
        restored: dict[str, dict[str, float]] = {n: {} for n in names}
        for line in stdout.splitlines():
            m = _RESTORED.match(line)
            if m and m.group(1) in restored:
                restored[m.group(1)][m.group(2)] = float(m.group(3))
        left: dict[str, dict[str, tuple[float, float]]] = {}
        report = _report(work / "flight")
        for n, ru in zip(names, rec_urls):
            tuned = (report or {}).get("vehicles", {}).get(n, {}).get("tuned_for_flight", {})
            want = sorted(set(WATCHED[backend]) | set(restored[n]) | set(tuned))
            now = recorders[n].read_parameters(want) if n in recorders else _read_params(ru, want)
            if not now:
                left[n] = {"(read-back)": (math.nan, math.nan)}  # nothing answered: unproven, said
                continue
            left[n] = {k: (restored[n][k], now[k]) for k in restored[n] if k in now and now[k] != restored[n][k]}
            left[n].update({k: (math.nan, math.nan) for k in tuned if k not in now})  # could not read back
            left[n].update({k: (tuned[k], now[k]) for k in tuned if k in now and now[k] == tuned[k] != 0
                            and k not in restored[n]})
        ev, b0 = judge(fleet, {n: r.rec for n, r in recorders.items()})
        return Flight(ev, b0, report, stdout, rc, records, left)
    finally:
        for r in relays.values():
            r.stop()
        for lr in recorders.values():
            with contextlib.suppress(OSError):
                lr.stop()  # (again after a read-back: closing twice is harmless)
        stop(instances)


def row(backend: str, case: str, fleet: FleetPlan, f: Flight, specs: dict[str, str], baseline: dict | None) -> dict:
    """One table row: worst UAV's figures, the silenced UAVs' during-outage clock error, pass/fail."""
    ev = f.ev
    uavs = ev["uavs"]
    p95 = max((r["clock_error_m"]["p95"] or math.inf) for r in uavs.values())
    arrivals = [r["arrival_error_s"] for r in uavs.values()]
    arrival = None if any(a is None for a in arrivals) else max(arrivals, key=abs)
    xt = max((r["cross_track_m"]["p95"] or math.inf) for r in uavs.values())
    during: dict[str, dict] = {}
    reported: list[str] = []
    for u in fleet.uavs:
        recs = f.records.get(u.name, [])
        windows = [(r.start_boot_s - f.b0[u.name], None if r.end_boot_s is None else r.end_boot_s - f.b0[u.name])
                   for r in recs if r.start_boot_s is not None]
        if u.name in uavs and windows:
            during[u.name] = clock_error_during(u.times_s, uavs[u.name]["clock_error_series_m"], windows)
        flown = (f.report or {}).get("vehicles", {}).get(u.name, {}).get("outages", [])
        if recs or flown:
            d = []
            for r, o in zip(recs, flown):
                ds = o["start_boot_s"] - r.start_boot_s
                de = "open" if r.end_boot_s is None or o.get("end_boot_s") is None else f"{o['end_boot_s'] - r.end_boot_s:+.1f}"
                d.append(f"start {ds:+.1f} end {de}")
            reported.append(f"{u.name}: {len(flown)}/{len(recs)} " + "; ".join(d))
    during_p95 = max((d["p95"] if d["p95"] is not None else math.inf) for d in during.values()) if during else None
    fails = []
    px4 = backend in ("mock-px4", "px4")
    if f.returncode != 0:
        fails.append(f"fly exit {f.returncode}")
    if px4:
        if baseline is None:
            fails.append("no baseline")
        else:
            for n, d in during.items():
                base = baseline["uavs"][n]["clock_error_m"]["p95"]
                if d["p95"] is None or d["p95"] > base / 2:
                    fails.append(f"{n} during {_f(d['p95'])} > {base / 2:.1f} (half missions alone)")
    else:
        if not p95 <= 30.0:
            fails.append("clock p95 > 30")
        if during_p95 is None or not during_p95 <= 30.0:
            fails.append("during p95 > 30")
    if arrival is None or abs(arrival) > 2.0:
        fails.append("arrival > 2 s")
    if ev["start_spread_s"] is None or ev["start_spread_s"] > 1.0:
        fails.append("spread > 1 s")
    if not ev["min_separation_m"] >= ev["d_min_m"]:
        fails.append("sep < d_min")
    for n, recs in f.records.items():
        flown = (f.report or {}).get("vehicles", {}).get(n, {}).get("outages", [])
        if len(flown) != len(recs):
            fails.append(f"{n} outages {len(flown)} reported of {len(recs)}")
    left = {n: d for n, d in f.params_left.items() if d}
    if left:
        fails.append("params left changed")
    if f.lost_s is not None and f.lost_s > 1.0:
        fails.insert(0, f"INVALID: mock stalled, model {f.lost_s:.0f} s behind its clock")
    return {"backend": backend, "case": case, "outage": "; ".join(f"{n} {s}" for n, s in specs.items()),
            "clock_p95_m": p95, "during_p95_m": during_p95,
            "during": "; ".join(f"{n} {_f(d['p95'])} ({d['points']} pts)" for n, d in during.items()),
            "arrival_s": arrival, "spread_s": ev["start_spread_s"], "xtrack_p95_m": xt,
            "min_sep_m": ev["min_separation_m"], "d_min_m": ev["d_min_m"], "outages_reported": "; ".join(reported),
            "params_left": "; ".join(f"{n}: " + ", ".join(f"{k} {b:g}->{a:g}" for k, (b, a) in d.items())
                                     for n, d in left.items()) or "none",
            "mock_lost_s": f.lost_s, "fly_exit": f.returncode, "result": "PASS" if not fails else "FAIL: " + ", ".join(fails)}


def _f(x, fmt=".1f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="mock-ap,mock-px4", help=f"comma separated: {', '.join(BACKENDS)}")
    ap.add_argument("--cases", default="a,b,c", help="comma separated: " + "; ".join(f"{k} {v}" for k, v in CASES.items()))
    ap.add_argument("--speedup", type=float, default=None,
                    help="mock sim s per wall s (default 10); ArduPlane --speedup (5); PX4_SIM_SPEED_FACTOR (4)")
    ap.add_argument("--csv", type=Path, default=None, help="write the rows here")
    ap.add_argument("--work", type=Path, default=None, help="keep plans, flights and logs here")
    ap.add_argument("--wind", default=None, metavar="SPEED,FROM_DEG,TURB",
                    help="ArduPilot backends: fly missions/plane_sitl_wind.yaml (planned for 6 m/s) in this wind "
                         "(mavplan fly --sim-wind, m/s, deg, m/s), e.g. 5,0,1; PX4 SIH has no wind")
    ap.add_argument("--tune-guidance", default="off", metavar="auto|off|SECONDS",
                    help="ArduPilot backends: mavplan fly --tune-guidance (default off: plane.parm's NAVL1_PERIOD 15, "
                         "as the rows before stop 24; fly's own default is auto)")
    ap.add_argument("--timed-hold", action="store_true",
                    help="PX4 backends: fly with mavplan fly --timed-hold (the hold ends on board at the release "
                         "instant); case c's outage then starts 1 s after fly says the UAV's timed hold is set")
    args = ap.parse_args()
    backends = args.backend.split(",")
    cases = args.cases.split(",")
    bad = [b for b in backends if b not in BACKENDS] + [c for c in cases if c not in CASES]
    if bad:
        print(f"unknown --backend/--cases value(s) {bad}: expected backends {BACKENDS}, cases {list(CASES)}",
              file=sys.stderr)
        return 2
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="fly_jam_bench_") as scratch:
        tmp = (args.work or Path(scratch)).resolve()
        tmp.mkdir(parents=True, exist_ok=True)
        plans: dict[str, Path] = {}
        ardupilot_scenario = "plane_sitl_wind" if args.wind else "plane_sitl"
        for scenario in (ardupilot_scenario, "px4_sitl"):
            if not any((b in ("mock-px4", "px4")) == (scenario == "px4_sitl") for b in backends):
                continue
            plans[scenario] = tmp / f"plan_{scenario}"
            subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / f"missions/{scenario}.yaml"), "-o",
                            str(plans[scenario]), "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
        for backend in backends:
            px4 = backend in ("mock-px4", "px4")
            plan = plans["px4_sitl" if px4 else ardupilot_scenario]
            fleet = load_fleet_plan(plan)
            mock = backend.startswith("mock")
            speedup = args.speedup or (10.0 if mock else 5 if backend == "arduplane" else 4)
            # fly's link timeout: 10 s of vehicle time at the speed-up (fly's clock is the wall's)
            # and the wait for a UAV still silent when the fleet is made safe (case c: silent to the end): 300 s of
            # vehicle time, not fly's default of 300 wall s
            extra = ["--link-timeout", f"{10.0 / speedup:g}", "--reacquire-timeout", f"{300.0 / speedup:g}"] if mock else []
            if not px4:
                extra += ["--onboard-clock", "--tune-guidance", args.tune_guidance] + (["--sim-wind", args.wind] if args.wind else [])
            elif args.timed_hold:
                extra += ["--timed-hold"]
            baseline = None
            if px4:
                work = tmp / f"{backend}_baseline"
                try:
                    fl = (fly_mock(plan, fleet, backend, {}, extra + ["--no-clock-keeping"], speedup, work) if mock
                          else fly_sitl(plan, fleet, backend, {}, ["--no-clock-keeping"], int(speedup), work))
                    baseline = fl.ev
                    print(f"{backend} missions alone (--no-clock-keeping, no outage): " + ", ".join(
                        f"{n} clock p95 {r['clock_error_m']['p95']:.1f} m arrival {_f(r['arrival_error_s'], '+.1f')} s"
                        for n, r in fl.ev["uavs"].items()) + f", spread {_f(fl.ev['start_spread_s'], '.2f')} s", flush=True)
                    rows.append({"backend": backend, "case": "baseline", "outage": "none (missions alone)",
                                 "clock_p95_m": max(r["clock_error_m"]["p95"] for r in fl.ev["uavs"].values()),
                                 "during_p95_m": None, "during": "", "arrival_s": max(
                                     (r["arrival_error_s"] or math.inf for r in fl.ev["uavs"].values()), key=abs),
                                 "spread_s": fl.ev["start_spread_s"], "xtrack_p95_m": max(
                                     r["cross_track_m"]["p95"] for r in fl.ev["uavs"].values()),
                                 "min_sep_m": fl.ev["min_separation_m"], "d_min_m": fl.ev["d_min_m"],
                                 "outages_reported": "", "params_left": "-", "mock_lost_s": fl.lost_s, "fly_exit": fl.returncode,
                                 "result": "baseline"})
                except AssertionError as exc:
                    print(f"{backend} baseline failed: {str(exc)[:1500]}", flush=True)
            for case in cases:
                specs = outage_specs(fleet, case)
                work = tmp / f"{backend}_{case}"
                started = time.monotonic()
                try:
                    fl = (fly_mock(plan, fleet, backend, specs, extra, speedup, work) if mock
                          else fly_sitl(plan, fleet, backend, specs, extra, int(speedup), work))
                except AssertionError as exc:
                    print(f"{backend} / {case}: flight not judged: {str(exc)[:1500]}", flush=True)
                    rows.append({"backend": backend, "case": case, "outage": "; ".join(specs.values()),
                                 "result": f"FAIL: not judged: {str(exc).splitlines()[0][:200]}"})
                    continue
                r = row(backend, case, fleet, fl, specs, baseline)
                rows.append(r)
                print("row: " + json.dumps(r, default=str), flush=True)
                tail = [ln for ln in fl.stdout.splitlines() if "failed" in ln or "OUT OF CONTACT" in ln
                        or "link back" in ln or "restored" in ln or "aborted" in ln or "out of reach" in ln]
                print(f"{backend} / {case}: {time.monotonic() - started:.0f} s wall, fly exit {fl.returncode}; "
                      + " | ".join(tail[-8:]), flush=True)
    cols = ("backend", "case", "outage", "clock_p95_m", "during_p95_m", "during", "arrival_s", "spread_s",
            "xtrack_p95_m", "min_sep_m", "d_min_m", "outages_reported", "params_left", "mock_lost_s", "fly_exit", "result")
    fmts = {"clock_p95_m": ".1f", "during_p95_m": ".1f", "arrival_s": "+.1f", "spread_s": ".2f",
            "xtrack_p95_m": ".1f", "min_sep_m": ".0f", "d_min_m": "g", "mock_lost_s": ".1f"}
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(_f(r.get(c), fmts[c]) if c in fmts else str(r.get(c, "-")) for c in cols) + " |")
    print("targets: clock p95 <= 30 m whole and during the outage (ArduPilot); PX4: during <= half the baseline's "
          "p95; |arrival| <= 2 s; spread <= 1 s; separation >= d_min; every outage reported; no parameter left changed."
          "  arrival: the worst UAV's; during: fleet-clock grid points inside the relay's own outage records.")
    if args.csv:
        with args.csv.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
