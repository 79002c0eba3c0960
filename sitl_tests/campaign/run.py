"""Fly one campaign draw: ``mavplan plan``, the vehicles (mock, ArduPlane SITL or PX4 SIH), ``mavplan fly``, the judgement.

:func:`fly_draw` returns one flat row (a dict; the CSV's columns, see
:data:`COLUMNS`).  Every step is bounded: the plan by ``PLAN_TIMEOUT_S``, the
flight by a wall time-out (``flight_bound_s``, or the caller's), after
which ``mavplan fly`` gets SIGTERM (it makes every vehicle safe and writes
``flight.json``) and, 30 s later, SIGKILL; the simulators and mock vehicles
are stopped by their PIDs in any case.

The judgement is made from the ``<uav>.tlog`` files ``mavplan fly`` writes
(every GLOBAL_POSITION_INT the vehicle sent, with its receive time), in the
frame the missions are flown in: horizontal position from latitude and
longitude, height = the plan's home height + ``relative_alt``.  So a home
whose altitude is off the plan's (a drawn condition) does not count as
tracking error; a fly stage that judges heights in AMSL does (that is the
issue's point).  Each vehicle's boot clock is put on the wall clock by a
local fit (:func:`sitl_tests.harness.local_wall_at`); t = 0 is the mean of
the start passes (crossings of q_u[0]), as in :func:`sitl_tests.harness.judge`.
``flight.json`` gives the states, the alarm, the events (when each UAV was
holding) and the release instants.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from mavplan.fly.flight import CLOCK_STEADY_WAIT_CIRCLES
from sitl_tests.campaign.draws import Draw

PLAN_TIMEOUT_S = 300.0
#: The issue's targets.
TARGETS = {"cross_track_p95_m": 15.0, "clock_error_p95_m": 30.0, "arrival_s": 2.0, "start_spread_s": 1.0,
           "start_circles": 3.0}
#: A UAV counts as airborne for the flight-wide separation above this height over its home (m).
AIRBORNE_M = 15.0

COLUMNS = [
    "label", "backend", "seed", "index", "uavs", "pattern", "homes", "horizon_s", "d_min_m", "closest_m",
    "lead_in_m", "wind_m_s", "wind_from_deg", "turbulence_m_s", "home_offset_m", "launch_delay_s", "latency_ms",
    "outcome", "reason", "started", "hold_radius_m", "hold_period_s", "start_wait_s", "clock_wait_s", "start_circles",
    "cross_track_p95_m", "clock_error_p95_m", "arrival_error_s", "start_spread_s", "min_separation_m",
    "min_separation_flight_m", "throughput_planned", "throughput_flown", "throughput_ratio",
    "ok_start", "ok_cross_track", "ok_clock", "ok_arrival", "ok_spread", "ok_separation", "ok_all",
    "plan_s", "fly_wall_s", "bound_s", "work",
]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def with_links(d: Draw) -> dict:
    """The draw's scenario with a placeholder link per UAV (system id i + 1); ``mavplan fly`` gets ``--link``."""
    doc = json.loads(json.dumps(d.scenario))
    for i, u in enumerate(doc["uavs"]):
        u["link"] = {"url": f"tcp:127.0.0.1:{5760 + 10 * i}", "sysid": i + 1}
    return doc


def plan_draw(d: Draw, work: Path, extra: list[str] | None = None) -> tuple[Path | None, float, str]:
    """(plan directory or None, seconds, the error's last lines) of ``mavplan plan`` on the draw (``extra``: more arguments)."""
    work.mkdir(parents=True, exist_ok=True)
    source = work / "scenario.yaml"
    source.write_text(yaml.safe_dump(with_links(d), sort_keys=False))
    (work / "draw.json").write_text(json.dumps({"seed": d.seed, "index": d.index, "firmware": d.firmware,
                                                "pattern": d.pattern, "homes": d.homes, "closest_m": d.closest_m,
                                                "conditions": d.conditions.__dict__}, indent=1))
    out = work / "plan"
    started = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "mavplan", "plan", str(source), "-o", str(out), "--monte-carlo", "0",
                               "--no-figures", *(extra or [])], capture_output=True, text=True, timeout=PLAN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return None, time.monotonic() - started, f"mavplan plan took longer than {PLAN_TIMEOUT_S:g} s"
    seconds = time.monotonic() - started
    (work / "plan.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0 or not (out / "solution.json").is_file():
        lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
        return None, seconds, " | ".join(lines[-2:])[:300]
    return out, seconds, ""


def flight_bound_s(d: Draw, speedup: float) -> float:
    """Wall seconds a flight of ``d`` may take before the campaign stops it.

    Vehicle time: 60 s boot and arming, 120 s per UAV of launch (take-off, climb-out, hold, the staggered
    launch), 4 hold circles of about 30 s, the lead-in, the schedule, the drawn launch delays; twice that in
    wall time at the speed-up (a loaded machine runs the simulators slower), plus 90 s of preflight.
    """
    vehicle_s = 60.0 + 120.0 * d.uav_count + 120.0 + 60.0 + d.horizon_s + max(d.conditions.launch_delay_s)
    return 90.0 + 2.0 * vehicle_s / speedup


# ----------------------------------------------------------------------------------------------- backends


class Backend:
    """Vehicles for one flight: ``links`` (UAV name -> ``--link`` value) and :meth:`stop` (by PID)."""

    links: dict[str, str]
    wind_arg: list[str]

    def stop(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


class MockBackend(Backend):
    """One ``mavplan mock-vehicle --fly`` process per UAV (its plan, home with the drawn offset, arm delay, latency)."""

    def __init__(self, fleet, d: Draw, work: Path, speedup: float):
        from mavplan.geodesy import enu_to_geodetic

        c = d.conditions
        self.procs: list[subprocess.Popen] = []
        self.links = {}
        self.wind_arg = ["--sim-wind", f"{c.wind_m_s:g},{c.wind_from_deg:g},{c.turbulence_m_s:g}"] if c.wind_m_s > 0 else []
        plan_dir = Path(fleet.source).parent
        try:
            for i, u in enumerate(fleet.uavs):
                lat, lon, h = enu_to_geodetic(*u.home_enu, fleet.origin)
                port = _free_udp_port()
                log = work / f"mock_{u.name}.log"
                cmd = [sys.executable, "-m", "mavplan", "mock-vehicle", "--fly", "--plans", str(plan_dir / f"{u.name}.plan"),
                       "--sysid", str(i + 1), "--udp", f"127.0.0.1:{port}", "--speedup", f"{speedup:g}",
                       "--home", f"{float(lat):.7f},{float(lon):.7f},{float(h) + c.home_alt_offset_m[i]:.2f}",
                       "--arm-delay", f"{23.0 + c.launch_delay_s[i]:g}"]
                if c.latency_ms[i] > 0:
                    cmd += ["--delay", f"{c.latency_ms[i]:g}"]
                with open(log, "wb") as f:
                    self.procs.append(subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True))
                self.links[u.name] = f"udpout:127.0.0.1:{port}@{i + 1}"
            deadline = time.monotonic() + 60.0
            for i, u in enumerate(fleet.uavs):  # each says where it listens once it is up
                log = work / f"mock_{u.name}.log"
                while b"connect a ground station" not in log.read_bytes():
                    if self.procs[i].poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"mock vehicle {u.name} did not start in 60 s: {log.read_text()[-500:]}")
                    time.sleep(0.2)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        _stop_procs(self.procs)


class ArduPlaneBackend(Backend):
    """One ArduPlane SITL per UAV (sitl_tests/harness.py), home altitude off by the drawn offset, behind a
    :class:`~sitl_tests.campaign.relay.TcpRelay` (latency; the launch delay as a late first connection)."""

    def __init__(self, fleet, d: Draw, work: Path, speedup: float, arduplane: tuple[Path, Path]):
        from mavplan.geodesy import enu_to_geodetic
        from sitl_tests.campaign.relay import TcpRelay
        from sitl_tests.harness import start_instances

        c = d.conditions
        homes = []
        for i, u in enumerate(fleet.uavs):
            lat, lon, h = enu_to_geodetic(*u.home_enu, fleet.origin)
            homes.append((float(lat), float(lon), float(h) + c.home_alt_offset_m[i]))
        self.wind_arg = ["--sim-wind", f"{c.wind_m_s:g},{c.wind_from_deg:g},{c.turbulence_m_s:g}"]
        self.instances = start_instances(*arduplane, work / "sitl", homes, speedup=int(speedup),
                                         sysids=[i + 1 for i in range(len(homes))])
        self.relays = [TcpRelay(5760 + 10 * inst.number, delay_s=c.latency_ms[i] / 1000.0,
                                connect_after_s=c.launch_delay_s[i] / speedup)
                       for i, inst in enumerate(self.instances)]
        self.links = {u.name: r.url for u, r in zip(fleet.uavs, self.relays)}

    def stop(self) -> None:
        from sitl_tests.harness import stop_instances

        for r in self.relays:
            r.close()
        stop_instances(self.instances)


class Px4Backend(Backend):
    """One PX4 SIH per UAV (sitl_tests/px4_harness.py), started in the order and at the wall times of the drawn
    launch delays, each API link through a :class:`~sitl_tests.campaign.relay.UdpRelay` (latency)."""

    def __init__(self, fleet, d: Draw, work: Path, speed_factor: float, root: Path):
        from mavplan.geodesy import enu_to_geodetic
        from sitl_tests.campaign.relay import UdpRelay
        from sitl_tests.px4_harness import start_px4_instances

        c = d.conditions
        self.wind_arg = []
        self.instances: list = []
        self.relays: list = []
        self.links = {}
        first = time.monotonic()
        try:
            for i in sorted(range(len(fleet.uavs)), key=lambda k: c.launch_delay_s[k]):
                u = fleet.uavs[i]
                wait = first + c.launch_delay_s[i] / speed_factor - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                lat, lon, _h = enu_to_geodetic(*u.home_enu, fleet.origin)
                inst = start_px4_instances(root, work / f"sitl_{u.name}", [(float(lat), float(lon))],
                                           speed_factor=int(speed_factor))[0]
                self.instances.append(inst)
                relay = UdpRelay(14540 + inst.number, delay_s=c.latency_ms[i] / 1000.0)
                self.relays.append(relay)
                self.links[u.name] = f"{relay.url}@{inst.sysid}"
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        from sitl_tests.px4_harness import stop_px4_instances

        for r in self.relays:
            r.close()
        stop_px4_instances(self.instances)


def _stop_procs(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each process by its PID, SIGKILL after 5 s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5.0)


# ----------------------------------------------------------------------------------------------- flying


#: Wall seconds ``mavplan fly`` has after SIGTERM to make the vehicles safe and write flight.json (a loaded
#: machine needed more than 30 s with four vehicles).
STOP_GRACE_S = 60.0
#: A flight whose UAVs all hold this many circles (at the nominal speed-up) without a start is stopped: "no start"
#: (fly's own bounded wait for clocks that keep pace with each other comes first).
NO_START_CIRCLES = 8.0 + CLOCK_STEADY_WAIT_CIRCLES
_HOLDING = re.compile(r"^(\S+): holding \(radius \d+ m, ([\d.]+) s per circle", re.M)


def _no_start_for(text: str, uavs: int, since: dict[str, float], speedup: float) -> float | None:
    """Wall seconds all ``uavs`` have held without a start, in circles past NO_START_CIRCLES; else None.

    ``since``: wall time each UAV was first seen holding in ``text`` (updated here).
    """
    if "start chosen" in text:
        return None
    now = time.monotonic()
    periods = {}
    for m in _HOLDING.finditer(text):
        since.setdefault(m.group(1), now)
        periods[m.group(1)] = float(m.group(2))
    if len(since) < uavs or not periods:
        return None
    held = now - max(since.values())
    return held if held * speedup / max(periods.values()) > NO_START_CIRCLES else None


#: Vehicle seconds from take-off within which a UAV is recognized as holding in every flight seen (climb-out,
#: the leg to the hold and the 25-s settle take 80-200 s); a UAV past it that is not holding is "not recognized".
HOLD_WAIT_S = 400.0
_TAKING_OFF = re.compile(r"^(\S+): AUTO, taking off", re.M)


def _hold_stalled(text: str, uavs: int, since: dict[str, float], speedup: float) -> str | None:
    """The UAVs airborne HOLD_WAIT_S vehicle seconds (at 60 % of the nominal speed-up) and not holding, once every UAV
    has taken off and the others hold; else None.  ``since``: wall time each take-off was first seen (updated)."""
    now = time.monotonic()
    for m in _TAKING_OFF.finditer(text):
        since.setdefault(m.group(1), now)
    if len(since) < uavs:
        return None
    held = {m.group(1) for m in _HOLDING.finditer(text)}
    # a loaded machine runs a simulator below its nominal speed-up: count the wall time at 60 % of it
    late = sorted(n for n, t in since.items() if n not in held and (now - t) * 0.6 * speedup > HOLD_WAIT_S)
    waiting = [n for n in since if n not in held and n not in late]
    return ", ".join(late) if late and not waiting else None


def run_fly(plan_dir: Path, links: dict[str, str], extra: list[str], out: Path, bound_s: float, *,
            speedup: float = 1.0) -> tuple[int, str, str, float]:
    """(exit status, why the campaign stopped it or "", output, wall s) of ``mavplan fly``.

    Stopped (SIGTERM, SIGKILL STOP_GRACE_S later) at ``bound_s`` wall seconds ("timeout"), or once every UAV has
    held NO_START_CIRCLES circles without a start being chosen ("no start"), or once the UAVs that are not
    holding have been airborne HOLD_WAIT_S vehicle seconds ("hold not recognized").
    """
    args = [sys.executable, "-m", "mavplan", "fly", str(plan_dir), "--no-live", "--no-figures", "-o", str(out)]
    for name, url in links.items():
        args += ["--link", f"{name}={url}"]
    out.mkdir(parents=True, exist_ok=True)
    log_path = out.parent / "fly.log"
    started = time.monotonic()
    stopped = ""
    since: dict[str, float] = {}
    took_off: dict[str, float] = {}
    with open(log_path, "w") as log:
        log.write(" ".join(args + extra) + "\n")
        log.flush()
        proc = subprocess.Popen(args + extra, stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        while proc.poll() is None:
            time.sleep(1.0)
            text = log_path.read_text(errors="replace")
            held = _no_start_for(text, len(links), since, speedup)
            stalled = _hold_stalled(text, len(links), took_off, speedup)
            if held is not None:
                stopped = f"no start after {held:.0f} wall s of every UAV holding"
            elif stalled is not None:
                stopped = f"{stalled} not holding {HOLD_WAIT_S:.0f} s after take-off"
            elif time.monotonic() - started > bound_s:
                stopped = f"timeout after {bound_s:.0f} wall s"
            if stopped:
                proc.send_signal(signal.SIGTERM)  # fly makes every vehicle safe and writes flight.json
                try:
                    proc.wait(timeout=STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10.0)
    return proc.returncode, stopped, log_path.read_text(errors="replace"), time.monotonic() - started


# ----------------------------------------------------------------------------------------------- judging


class Track:
    """One vehicle's recorded positions: boot s, wall s (receive time), ENU m in the mission's frame, height over home."""

    def __init__(self, boot: np.ndarray, wall: np.ndarray, enu: np.ndarray, rel: np.ndarray):
        self.boot, self.wall, self.enu, self.rel = boot, wall, enu, rel

    def wall_at(self, boot_q: float) -> tuple[float, float]:
        from sitl_tests.harness import local_wall_at

        return local_wall_at(boot_q, self.boot, self.wall)


def read_tlog_track(path: Path, sysid: int | None, origin, home_up_m: float) -> Track | None:
    """GLOBAL_POSITION_INT of ``path`` (from ``sysid``, or any non-GCS sender), None when it holds none."""
    from mavplan.geodesy import geodetic_to_enu
    from mavplan.link.connection import mavutil

    if not path.is_file():
        return None
    conn = mavutil.mavlink_connection(str(path))
    boot, wall, lat, lon, rel = [], [], [], [], []
    try:
        while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            src = m.get_srcSystem()
            if (sysid is not None and src != sysid) or src == 255 or (m.lat == 0 and m.lon == 0):
                continue
            b = m.time_boot_ms / 1000.0
            if boot and b <= boot[-1]:
                continue
            boot.append(b)
            wall.append(float(getattr(m, "_timestamp", 0.0)))
            lat.append(m.lat * 1e-7)
            lon.append(m.lon * 1e-7)
            rel.append(m.relative_alt * 1e-3)
    finally:
        conn.close()
    if len(boot) < 20:
        return None
    r = np.array(rel)
    up = home_up_m + r
    e, n, _u = geodetic_to_enu(np.array(lat), np.array(lon), origin.height_m + up, origin)
    return Track(np.array(boot), np.array(wall), np.column_stack([e, n, up]), r)


def _flight_separation(tracks: dict[str, Track]) -> float:
    """Smallest 3-D distance (m) of any two airborne vehicles over the whole recording, on the wall clock."""
    names = list(tracks)
    best = math.inf
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = tracks[names[i]], tracks[names[j]]
            lo, hi = max(a.wall[0], b.wall[0]), min(a.wall[-1], b.wall[-1])
            if hi <= lo:
                continue
            grid = np.arange(lo, hi, 0.05)
            pa = np.column_stack([np.interp(grid, a.wall, a.enu[:, k]) for k in range(3)])
            pb = np.column_stack([np.interp(grid, b.wall, b.enu[:, k]) for k in range(3)])
            up = (np.interp(grid, a.wall, a.rel) > AIRBORNE_M) & (np.interp(grid, b.wall, b.rel) > AIRBORNE_M)
            if up.any():
                best = min(best, float(np.min(np.linalg.norm(pa - pb, axis=1)[up])))
    return best


def _state_boot(vehicle: dict, state: str) -> float | None:
    for e in vehicle.get("events", []):
        if e.get("kind") == "state" and str(e.get("text", "")).endswith(f"-> {state}") and e.get("boot_s") is not None:
            return float(e["boot_s"])
    return None


def _next_state_boot(vehicle: dict, after_boot: float, default: float) -> float:
    """Boot time of the vehicle's first state change after ``after_boot`` (the end of its hold without a release)."""
    for e in vehicle.get("events", []):
        b = e.get("boot_s")
        if e.get("kind") == "state" and b is not None and float(b) > after_boot:
            return float(b)
    return default


def _release_boot(vehicle: dict) -> float | None:
    for e in vehicle.get("events", []):
        if str(e.get("text", "")).startswith("release") and e.get("boot_s") is not None:
            return float(e["boot_s"])
    r = vehicle.get("release_boot_s")
    return None if r is None else float(r)


def _hold_figures(track: Track, centre: np.ndarray | None, t_from: float, t_to: float) -> tuple[float | None, float | None]:
    """(mean radius m, period s of one circle) flown about ``centre`` between boot times ``t_from`` and ``t_to``."""
    sel = (track.boot >= t_from) & (track.boot <= t_to)
    if centre is None or sel.sum() < 10:
        return None, None
    rel = track.enu[sel, :2] - centre[:2]
    ang = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    turned = abs(float(ang[-1] - ang[0]))
    period = None if turned < 2 * math.pi else 2 * math.pi * float(track.boot[sel][-1] - track.boot[sel][0]) / turned
    return float(np.mean(np.linalg.norm(rel, axis=1))), period


def start_pass_boot(boot: np.ndarray, enu: np.ndarray, trajectory: np.ndarray, release_boot: float | None) -> float | None:
    """Boot time (s) of the start pass: the first crossing of q[0]'s plane, toward q[1], after the release.

    Only after the release: a climb-out from a shared home can cross that plane near q[0] before the
    hold (campaign flights ap-2414-12 and -13 were judged from such crossings, 98 s apart and 290 s
    early, while `mavplan fly` itself measured a start spread of 0.0-0.05 s).  Without a known release
    (None) the whole track is searched.
    """
    from mavplan.fly.analysis import crossing_time

    after = boot >= release_boot if release_boot is not None else np.ones(len(boot), bool)
    return crossing_time(boot[after], enu[after], trajectory[0], trajectory[1] - trajectory[0])


def read_tracks(fleet, out: Path, vehicles: dict) -> dict[str, Track]:
    """Each UAV's :class:`Track` from ``out/<uav>.tlog`` (its sysid from flight.json's ``vehicles``, else the plan's)."""
    tracks: dict[str, Track] = {}
    for i, u in enumerate(fleet.uavs):
        sysid = vehicles.get(u.name, {}).get("sysid") or (u.link.sysid if u.link else None) or i + 1
        t = read_tlog_track(out / f"{u.name}.tlog", sysid, fleet.origin, float(u.home_enu[2]))
        if t is not None:
            tracks[u.name] = t
    return tracks


def start_passes(fleet, tracks: dict[str, Track], vehicles: dict) -> dict[str, tuple[float, float, float]]:
    """Per UAV that passed its start after its release: (boot s, wall s, vehicle s per wall s) of that pass."""
    passes = {}
    for u in fleet.uavs:
        t = tracks.get(u.name)
        if t is None:
            continue
        b = start_pass_boot(t.boot, t.enu, u.trajectory, _release_boot(vehicles.get(u.name, {})))
        if b is not None:
            passes[u.name] = (b, *t.wall_at(b))
    return passes


def fleet_clock(passes: dict[str, tuple[float, float, float]]) -> dict[str, float]:
    """Each UAV's boot second of the fleet's t = 0: the mean wall instant of the start passes, on its own clock."""
    if not passes:
        return {}
    w0 = float(np.mean([w for _b, w, _r in passes.values()]))
    return {name: b - (w - w0) * r for name, (b, w, r) in passes.items()}


def judge(fleet, out: Path, report: dict | None) -> dict:
    """The figures of one flight from its tlogs and flight.json (see the module docstring); missing ones are None."""
    from mavplan.fly.analysis import evaluate_fleet

    vehicles = (report or {}).get("vehicles", {})
    tracks = read_tracks(fleet, out, vehicles)
    res: dict = {"started": False}
    if len(tracks) >= 2:
        res["min_separation_flight_m"] = _flight_separation(tracks)
    # holds and the start
    holding_wall, release_wall, radii, periods = {}, {}, [], {}
    for u in fleet.uavs:
        v, t = vehicles.get(u.name, {}), tracks.get(u.name)
        hb = _state_boot(v, "holding")
        if t is None or hb is None:
            continue
        holding_wall[u.name] = t.wall_at(hb)[0]
        rb = _release_boot(v)
        if rb is not None:
            release_wall[u.name] = t.wall_at(rb)[0]
        centre = None
        with contextlib.suppress(AttributeError):
            centre = np.asarray(u.mission.release.hold_centre_enu, dtype=float)
        end = rb if rb is not None else _next_state_boot(v, hb, float(t.boot[-1]))
        r, p = _hold_figures(t, centre, hb - 25.0, min(end, hb + 60.0))  # the circles flown while settled
        if r is not None:
            radii.append(r)
        if p is not None:
            periods[u.name] = p
    if radii:
        res["hold_radius_m"] = float(np.mean(radii))
    if periods:
        res["hold_period_s"] = float(np.mean(list(periods.values())))
    rate = float(np.mean([t.wall_at(t.boot[-1])[1] for t in tracks.values()])) if tracks else 1.0
    if len(holding_wall) == len(fleet.uavs):
        last = max(holding_wall, key=holding_wall.__getitem__)
        # circles of the fleet's longest hold, as fly's --start-circles bound counts them
        period = max(periods.values()) if periods else None
        if len(release_wall) == len(fleet.uavs):
            wait = (max(release_wall.values()) - holding_wall[last]) * rate
        else:  # never started: the wait so far is a lower bound
            end_wall = min(t.wall[-1] for t in tracks.values())
            wait = (end_wall - holding_wall[last]) * rate
            res["start_wait_lower_bound"] = True
        # the start's count begins once the clocks keep their pace (mavplan.fly.flight.CLOCK_STEADY_TOLERANCE)
        clock_wait = float(((report or {}).get("start") or {}).get("clock_wait_s") or 0.0)
        if clock_wait:
            res["clock_wait_s"] = clock_wait
        wait -= clock_wait
        res["start_wait_s"] = wait
        if period:
            res["start_circles"] = wait / period
    # the timed part, on the fleet's clock from the start passes
    passes = start_passes(fleet, tracks, vehicles)
    b0 = fleet_clock(passes)
    if len(passes) == len(fleet.uavs):
        res["started"] = True
        on_clock = {name: (tracks[name].boot - b0[name], tracks[name].enu) for name in b0}
        ev = evaluate_fleet(fleet, on_clock)
        ev.pop("flown", None)
        per = ev["uavs"].values()
        xt = [r["cross_track_m"]["p95"] for r in per]
        ce = [r["clock_error_m"]["p95"] for r in per]
        arr = [r["arrival_error_s"] for r in per]
        res["cross_track_p95_m"] = None if None in xt else max(xt)
        res["clock_error_p95_m"] = None if None in ce else max(ce)
        res["arrival_error_s"] = None if None in arr else max(arr, key=abs)
        res["start_spread_s"] = (max(w for _b, w, _r in passes.values()) - min(w for _b, w, _r in passes.values())) * rate
        res["min_separation_m"] = ev["min_separation_m"]
        res["throughput_planned"] = ev["throughput_planned_bits_per_hz"]
        res["throughput_flown"] = ev["throughput_realized_bits_per_hz"]
    return res


def state_before_abort(vehicle: dict) -> str | None:
    """A vehicle's last state before it was made safe ("aborted: MODE", "abort failed: MODE"), from its state
    events; else its state."""
    for e in reversed(vehicle.get("events", [])):
        text = str(e.get("text", ""))
        if e.get("kind") == "state" and " -> " in text:
            before, after = text.split(" -> ", 1)
            return before if after.startswith("abort") else after
    return vehicle.get("state")


def log_states(output: str) -> dict[str, str]:
    """Each UAV's last state as ``mavplan fly``'s output says it (for a flight that left no flight.json)."""
    m = re.search(r"^launch order: (.+)$", output, re.M)
    if not m:
        return {}
    states = {}
    for name in (n.strip() for n in m.group(1).split(",")):
        if f"{name}: holding (" in output:
            states[name] = "holding"
        elif f"{name}: AUTO, taking off" in output:
            states[name] = "to hold"
        else:
            states[name] = "preflight ok"
    return states


def classify(code: int, stopped: str, report: dict | None, output: str, res: dict, hard_min_m: float) -> tuple[str, str]:
    """(outcome, reason): flown, no start, hold not recognized, timeout, abort: separation (true/false),
    abort: link, abort: other, preflight failed, bad input, error."""
    states = {n: state_before_abort(v) for n, v in (report or {}).get("vehicles", {}).items()} or log_states(output)
    state_text = ", ".join(f"{n} {s}" for n, s in states.items())
    if stopped:
        if stopped.startswith("no start") or (states and all(s == "holding" for s in states.values())):
            return "no start", f"{stopped}: no start chosen ({state_text})"
        if "not holding" in stopped or any(s == "to hold" for s in states.values()):
            return "hold not recognized", f"{stopped} ({state_text})"
        return "timeout", f"{stopped} ({state_text or 'no flight.json'})"
    if code == 0 and report and report.get("ok"):
        return "flown", ""
    alarm = (report or {}).get("alarm") or ""
    if alarm:
        low = alarm.lower()
        if "apart" in low or "separation" in low or "d_min" in low:
            flown_min = res.get("min_separation_flight_m", math.inf)
            truth = "true" if flown_min < hard_min_m else "false"
            return f"abort: separation ({truth})", f"{alarm} [recorded minimum {flown_min:.0f} m, hard minimum {hard_min_m:.0f} m]"
        if "silent" in low or "link" in low:
            return "abort: link", alarm
        return "abort: other", alarm
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error") or "preflight" in ln.lower()]
    if code == 2:
        return "bad input", " | ".join(errors[-2:] or lines[-2:])[:300]
    if report is None:
        return "preflight failed" if errors else "error", " | ".join(errors[-2:] or lines[-2:])[:300]
    return "error", " | ".join(lines[-2:])[:300]


def _row(d: Draw, backend: str, work: Path) -> dict:
    c = d.conditions
    row: dict = {k: None for k in COLUMNS}
    prefix = {"mock": "mo", "arduplane": "ap", "px4": "px"}.get(backend, backend)
    row.update(label=f"{prefix}-{d.label}", backend=backend, seed=d.seed, index=d.index, uavs=d.uav_count,
               pattern=d.pattern, homes=d.homes, horizon_s=d.horizon_s, d_min_m=d.d_min_m, closest_m=d.closest_m,
               wind_m_s=c.wind_m_s, wind_from_deg=c.wind_from_deg, turbulence_m_s=c.turbulence_m_s,
               home_offset_m="/".join(f"{h:+.1f}" for h in c.home_alt_offset_m),
               launch_delay_s="/".join(f"{x:.0f}" for x in c.launch_delay_s),
               latency_ms="/".join(f"{x:.0f}" for x in c.latency_ms), work=str(work))
    return row


def _lead_ins(row: dict, fleet) -> None:
    with contextlib.suppress(AttributeError):
        leads = [float(u.mission.release.lead_in_m) for u in fleet.uavs]
        row["lead_in_m"] = f"{min(leads):.0f}-{max(leads):.0f}"


def fly_draw(d: Draw, backend: str, work: Path, *, speedup: float, extra: list[str] | None = None,
             bound_s: float | None = None, hard_min_m: float | None = None,
             arduplane: tuple[Path, Path] | None = None, px4: Path | None = None,
             plan_extra: list[str] | None = None) -> dict:
    """Plan ``d``, fly it on ``backend`` (mock, arduplane, px4) and judge it: one row (see :data:`COLUMNS`).

    ``extra``: more arguments of ``mavplan fly``; ``plan_extra``: of ``mavplan plan`` (``--effort thorough``).

    What the flight gave (exit status, why it was stopped, wall time) is kept in ``work/run.json``, so
    :func:`rejudge` can judge it again.
    """
    row = _row(d, backend, work)
    plan_dir, row["plan_s"], err = plan_draw(d, work, plan_extra)
    if plan_dir is None:
        row.update(outcome="plan failed", reason=err, ok_all=False)
        return row
    from mavplan.fly.plan import load_fleet_plan

    fleet = load_fleet_plan(plan_dir)
    _lead_ins(row, fleet)
    bound = bound_s if bound_s is not None else flight_bound_s(d, speedup)
    row["bound_s"] = round(bound)
    vehicles: Backend
    try:
        if backend == "mock":
            vehicles = MockBackend(fleet, d, work, speedup)
        elif backend == "arduplane":
            assert arduplane is not None, "the arduplane backend needs MAVPLAN_ARDUPLANE"
            vehicles = ArduPlaneBackend(fleet, d, work, speedup, arduplane)
        elif backend == "px4":
            assert px4 is not None, "the px4 backend needs MAVPLAN_PX4"
            vehicles = Px4Backend(fleet, d, work, speedup, px4)
        else:
            raise ValueError(f"backend: got {backend!r}, expected mock, arduplane or px4")
    except (RuntimeError, OSError) as exc:
        row.update(outcome="simulator failed", reason=str(exc)[:300], ok_all=False)
        return row
    out = work / "flight"
    try:
        code, stopped, output, row["fly_wall_s"] = run_fly(plan_dir, vehicles.links, vehicles.wind_arg + list(extra or []),
                                                           out, bound, speedup=speedup)
    finally:
        vehicles.stop()
    (work / "run.json").write_text(json.dumps({"code": code, "stopped": stopped, "fly_wall_s": row["fly_wall_s"],
                                               "bound_s": row["bound_s"], "plan_s": row["plan_s"]}))
    return _judged(row, d, fleet, out, code, stopped, output, hard_min_m)


def rejudge(d: Draw, backend: str, work: Path, *, hard_min_m: float | None = None) -> dict | None:
    """The row of a flight already flown in ``work`` (its run.json, tlogs, flight.json), judged again; None if absent."""
    from mavplan.fly.plan import load_fleet_plan

    meta_path = work / "run.json"
    if not meta_path.is_file():
        return None
    meta = json.loads(meta_path.read_text())
    row = _row(d, backend, work)
    row.update(fly_wall_s=meta.get("fly_wall_s"), bound_s=meta.get("bound_s"), plan_s=meta.get("plan_s"))
    fleet = load_fleet_plan(work / "plan")
    _lead_ins(row, fleet)
    output = (work / "fly.log").read_text(errors="replace") if (work / "fly.log").is_file() else ""
    return _judged(row, d, fleet, work / "flight", int(meta["code"]), str(meta["stopped"]), output, hard_min_m)


def _judged(row: dict, d: Draw, fleet, out: Path, code: int, stopped: str, output: str, hard_min_m: float | None) -> dict:
    hard_min = hard_min_m if hard_min_m is not None else d.d_min_m / 2.0
    report = None
    with contextlib.suppress(OSError, ValueError):
        report = json.loads((out / "flight.json").read_text())
    try:
        res = judge(fleet, out, report)
    except Exception as exc:  # a judgement that fails is recorded, never the campaign's end
        res = {"started": False, "judge_error": f"{type(exc).__name__}: {exc}"}
    row["outcome"], row["reason"] = classify(code, stopped, report, output, res, hard_min)
    if res.get("judge_error"):
        row["reason"] = (row["reason"] + " | judge: " + res["judge_error"]).strip(" |")
    for k in ("started", "hold_radius_m", "hold_period_s", "start_wait_s", "clock_wait_s", "start_circles", "cross_track_p95_m",
              "clock_error_p95_m", "arrival_error_s", "start_spread_s", "min_separation_m", "min_separation_flight_m",
              "throughput_planned", "throughput_flown"):
        if k in res:
            row[k] = res[k]
    if res.get("start_wait_lower_bound"):
        row["reason"] = (row["reason"] + f" | waited >= {res['start_wait_s']:.0f} s since the last hold").strip(" |")
    if row["throughput_flown"] is not None and row["throughput_planned"]:
        row["throughput_ratio"] = row["throughput_flown"] / row["throughput_planned"]
    _targets(row, d.d_min_m)
    return row


def _targets(row: dict, d_min: float) -> None:
    """The ok_* columns: each target met (False when its figure is missing)."""
    def le(key: str, bound: float, absolute: bool = False) -> bool:
        x = row.get(key)
        return x is not None and (abs(x) if absolute else x) <= bound

    row["ok_start"] = bool(row.get("started")) and le("start_circles", TARGETS["start_circles"])
    row["ok_cross_track"] = le("cross_track_p95_m", TARGETS["cross_track_p95_m"])
    row["ok_clock"] = le("clock_error_p95_m", TARGETS["clock_error_p95_m"])
    row["ok_arrival"] = le("arrival_error_s", TARGETS["arrival_s"], absolute=True)
    row["ok_spread"] = le("start_spread_s", TARGETS["start_spread_s"])
    row["ok_separation"] = row.get("min_separation_m") is not None and row["min_separation_m"] >= d_min
    row["ok_all"] = row["outcome"] == "flown" and all(row[k] for k in ("ok_start", "ok_cross_track", "ok_clock",
                                                                          "ok_arrival", "ok_spread", "ok_separation"))


def environment_paths() -> tuple[tuple[Path, Path] | None, Path | None]:
    """(ArduPlane binary and defaults, PX4 folder) from MAVPLAN_ARDUPLANE / MAVPLAN_PX4, None where unset."""
    from sitl_tests.harness import arduplane_paths
    from sitl_tests.px4_harness import px4_root

    return arduplane_paths(), px4_root()


def sitl_available(backend: str) -> str | None:
    """None when ``backend``'s simulator is there, else why not (for a skip)."""
    arduplane, px4 = environment_paths()
    if backend == "arduplane":
        if arduplane is None:
            return "MAVPLAN_ARDUPLANE is not set (path of an ArduPlane SITL binary)"
        if not arduplane[0].is_file() or not os.access(arduplane[0], os.X_OK):
            return f"MAVPLAN_ARDUPLANE={arduplane[0]} is not an executable file"
    if backend == "px4":
        if px4 is None:
            return "MAVPLAN_PX4 is not set (a PX4 SITL folder with bin/px4 and etc/)"
        if not (px4 / "bin" / "px4").is_file():
            return f"MAVPLAN_PX4={px4} has no bin/px4"
    return None
