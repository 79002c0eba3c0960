"""Start ArduPlane SITL instances for a test, record them on their second port, stop them by PID.

``MAVPLAN_ARDUPLANE`` names the ``arduplane`` binary (its ``plane.parm`` beside
it, or ``MAVPLAN_ARDUPLANE_DEFAULTS``).  Each instance runs in its own working
directory with ``--wipe``, its own ``-I N`` (chosen free by probing its TCP
ports 5760+10N .. 5763+10N, so parallel runs do not collide) and ``--sysid``,
the home given, and ``LOG_BITMASK 0`` (no 100 MB dataflash logs).

:class:`Observer` is the test's own recording: a second MAVLink connection
to the simulator's SERIAL1 (TCP 5762+10N), independent of ``mavplan fly``,
with GLOBAL_POSITION_INT at 10 Hz of the vehicle's clock.  Its positions
carry the vehicle's ``time_boot_ms`` and the local receive time, from which
:func:`judge` maps every instance onto one timeline.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavplan.fly.analysis import crossing_time, evaluate_fleet
from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu
from mavplan.link.connection import mavlink, open_connection
from mavplan.link.relay import FaultRelay, parse_outage


def arduplane_paths() -> tuple[Path, Path] | None:
    """(binary, defaults) from the environment, or None when MAVPLAN_ARDUPLANE is unset."""
    text = os.environ.get("MAVPLAN_ARDUPLANE", "").strip()
    if not text:
        return None
    binary = Path(text).resolve()
    defaults = Path(os.environ.get("MAVPLAN_ARDUPLANE_DEFAULTS", "") or binary.parent / "plane.parm").resolve()
    return binary, defaults


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instances(count: int, *, first: int = 0, last: int = 60) -> list[int]:
    """``count`` instance numbers whose four TCP ports are all free now."""
    found = []
    for n in range(first, last):
        if all(_port_free(5760 + 10 * n + k) for k in range(4)):
            found.append(n)
            if len(found) == count:
                return found
    raise RuntimeError(f"no {count} free ArduPlane instance numbers in {first}..{last}")


@dataclass
class Instance:
    number: int
    sysid: int
    process: subprocess.Popen
    workdir: Path

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{5760 + 10 * self.number}"

    @property
    def observer_url(self) -> str:
        return f"tcp:127.0.0.1:{5762 + 10 * self.number}"


def start_instances(binary: Path, defaults: Path, root: Path, homes: list[tuple[float, float, float]],
                    *, speedup: int = 5, sysids: list[int] | None = None, first: int = 0,
                    params: dict[str, float] | None = None,
                    scripts: list[dict[str, Path]] | None = None, wipe: bool = True) -> list[Instance]:
    """One ArduPlane process per home (lat, lon, alt AMSL), each in ``root/I<N>``.

    ``params``: further defaults for every instance (e.g. SCR_ENABLE 1; ``--wipe`` applies them at boot);
    ``scripts``: per instance, files to put in its ``scripts/`` ({name on the vehicle: source}).

    ``wipe`` False: no ``--wipe``, so parameters set over MAVLink survive a reboot (SITL re-executes itself
    with its arguments on a reboot, and ``--wipe`` would reset them to the defaults files again).
    """
    sysids = sysids or list(range(1, len(homes) + 1))
    extra = root / "extra.parm"
    root.mkdir(parents=True, exist_ok=True)
    extra.write_text("LOG_BITMASK 0\n" + "".join(f"{k} {v:g}\n" for k, v in (params or {}).items()))
    numbers = free_instances(len(homes), first=first)
    out = []
    try:
        for n, sysid, (lat, lon, alt) in zip(numbers, sysids, homes):
            wd = root / f"I{n}"
            wd.mkdir(parents=True, exist_ok=True)
            if scripts is not None:
                (wd / "scripts").mkdir(exist_ok=True)
                for name, src in scripts[len(out)].items():
                    shutil.copy(src, wd / "scripts" / name)
            cmd = [str(binary), "--model", "plane", "--defaults", f"{defaults},{extra}", "-I", str(n),
                   "--sysid", str(sysid), "--speedup", str(speedup), *(["--wipe"] if wipe else []), "--home", f"{lat},{lon},{alt},353"]
            log = open(wd / "sitl.log", "wb")  # noqa: SIM115 - owned by the process
            proc = subprocess.Popen(cmd, cwd=wd, stdout=log, stderr=subprocess.STDOUT)
            out.append(Instance(n, sysid, proc, wd))
        deadline = time.monotonic() + 20.0
        for inst in out:  # wait until SERIAL0 listens
            while True:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", 5760 + 10 * inst.number)) == 0:
                        break
                if inst.process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"ArduPlane -I {inst.number} did not start (see {inst.workdir}/sitl.log)")
                time.sleep(0.2)
    except BaseException:
        stop_instances(out)
        raise
    return out


def stop_instances(instances) -> None:
    """SIGTERM each simulator process by its PID, SIGKILL after 5 s (anything with a ``process``: ArduPlane, PX4)."""
    for inst in instances:
        if inst.process.poll() is None:
            inst.process.send_signal(signal.SIGTERM)
    for inst in instances:
        try:
            inst.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            inst.process.kill()
            inst.process.wait(timeout=5.0)


@dataclass
class Observer:
    """The test's own recording of one simulator on its second port (see the module docstring)."""

    url: str
    origin: GeodeticOrigin
    #: metres the simulator's home is above the plan's: taken off the reported altitude, so the track is judged in
    #: the relative-altitude mission's own frame (heights above the vehicle's home, on the plan's home)
    alt_offset_m: float = 0.0
    boot_s: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)  # local monotonic receive time of each report
    enu: list[np.ndarray] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> Observer:
        self._conn = open_connection(self.url)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        conn = self._conn
        last_req = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_req > 2.0:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if len(self.boot_s) < 5:
                    conn.mav.command_long_send(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5, 0, 0, 0, 0, 0)
                last_req = now
            msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.2)
            if msg is None:
                continue
            wall = time.monotonic()
            b = msg.time_boot_ms / 1000.0
            if (self.boot_s and b <= self.boot_s[-1]) or (msg.lat == 0 and msg.lon == 0):
                continue  # a repeat, or no position yet
            e, n, u = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3 - self.alt_offset_m, self.origin)
            self.boot_s.append(b)
            self.wall.append(wall)
            self.enu.append(np.array([float(e), float(n), float(u)]))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._conn.close()

    def track(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.boot_s), np.array(self.enu)


def local_wall_at(boot_q: float, boot: np.ndarray, wall: np.ndarray, half_window_s: float = 10.0) -> tuple[float, float]:
    """(wall time, speed-up) of vehicle time ``boot_q`` from a line fitted to the reports within
    ``half_window_s`` vehicle seconds of it: a simulator's speed drifts with the machine's load, so
    one line over a whole flight would not do; link latency averages out over the window."""
    sel = np.abs(boot - boot_q) <= half_window_s
    if sel.sum() < 5:
        sel = np.argsort(np.abs(boot - boot_q))[:20]
    slope, icpt = np.polyfit(boot[sel], wall[sel], 1)
    return float(slope * boot_q + icpt), float(1.0 / slope)


def judge(fleet, observers: dict[str, Observer]) -> dict:
    """Evaluate the flight from the observers' recordings (the test's own, not the controller's).

    Each vehicle's start pass (crossing of q_u[0]) is found on its own clock
    and placed on the wall clock by :func:`local_wall_at`; the fleet's t0 is
    the mean of those wall instants, and each vehicle's plan time is its own
    boot time since *its* boot time at that instant.  The start spread is the
    spread of the wall instants in vehicle seconds.
    """
    passes_wall, rates, tracks = {}, {}, {}
    raw = {}
    for u in fleet.uavs:
        boot, pos = observers[u.name].track()
        wall = np.array(observers[u.name].wall)
        q = u.trajectory
        b_pass = crossing_time(boot, pos, q[0], q[1] - q[0])
        assert b_pass is not None, f"{u.name} never passed its start point"
        passes_wall[u.name], rates[u.name] = local_wall_at(b_pass, boot, wall)
        raw[u.name] = (boot, pos, b_pass)
    w0 = float(np.mean(list(passes_wall.values())))
    for name, (boot, pos, b_pass) in raw.items():
        b0 = b_pass - (passes_wall[name] - w0) * rates[name]  # its boot time at the fleet's t0
        tracks[name] = (boot - b0, pos)
    ev = evaluate_fleet(fleet, tracks)
    ev.pop("flown")
    rate = float(np.mean(list(rates.values())))
    ev["start_passes_s"] = {n: (w - w0) * rate for n, w in passes_wall.items()}
    ev["start_spread_s"] = (max(passes_wall.values()) - min(passes_wall.values())) * rate
    ev["speedup"] = rates
    return ev


def assert_home_offset_noted(report: dict, offset_m: float, plan_home_m: float, *, within_m: float = 2.0) -> None:
    """Each UAV's preflight noted its home ``offset_m`` above (negative: below) the plan's, and it was held.

    The note names the offset, the plan's home altitude and ``--home-alt-warn``; the hold was recognized
    ("holding (radius"), i.e. judged above the vehicle's own home, not against the plan's AMSL heights.
    """
    said = [e["text"] for e in report["events"]]
    side = "above" if offset_m > 0 else "below"
    for name in report["vehicles"]:
        note = next(t for t in said if t.startswith(f"{name}: note: home altitude"))
        seen = float(note.split(" m AMSL, ")[1].split(f" m {side}")[0])
        assert abs(seen - abs(offset_m)) <= within_m, note
        assert f"{side} the plan's home ({plan_home_m:.1f} m), more than --home-alt-warn 10 m" in note, note
        assert any(t.startswith(f"{name}: holding (radius") for t in said), said


def fly_and_judge(arduplane: tuple[Path, Path], planned: Path, tmp_path: Path, extra: list[str], *, speedup: int = 5,
                  allow_failure: bool = False, params: dict[str, float] | None = None,
                  scripts: list[dict[str, Path]] | None = None,
                  home_alt_offset_m: float = 0.0) -> tuple[dict, dict, subprocess.CompletedProcess]:
    """Start one simulator per UAV of ``planned``, run ``mavplan fly`` on them (a subprocess), and judge the
    flight from the observers' own recordings (:func:`judge`); the simulators are stopped in any case.

    ``home_alt_offset_m``: each simulator's home that much above the plan's (the relative-altitude missions
    are then flown that much higher, and judged in their own frame)."""
    fleet = load_fleet_plan(planned)
    homes = []
    for u in fleet.uavs:
        lat, lon, h = enu_to_geodetic(*u.home_enu, fleet.origin)
        homes.append((float(lat), float(lon), float(h) + home_alt_offset_m))
    binary, defaults = arduplane
    sysids = [u.link.sysid or i + 1 for i, u in enumerate(fleet.uavs)]  # type: ignore[union-attr]
    instances = start_instances(binary, defaults, tmp_path / "sitl", homes, speedup=speedup, sysids=sysids,
                                params=params, scripts=scripts)
    observers: dict[str, Observer] = {}
    try:
        links = []
        for u, inst in zip(fleet.uavs, instances):
            links += ["--link", f"{u.name}={inst.url}"]
        out = tmp_path / "flight"
        proc = subprocess.Popen([sys.executable, "-m", "mavplan", "fly", str(planned), *links, "--no-live", "-o", str(out),
                                 *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        time.sleep(3.0)  # the simulation starts once mavplan holds SERIAL0; the observer joins on SERIAL1
        for u, inst in zip(fleet.uavs, instances):
            observers[u.name] = Observer(inst.observer_url, fleet.origin, alt_offset_m=home_alt_offset_m).start()
        try:
            stdout, _ = proc.communicate(timeout=900)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, _ = proc.communicate()
            raise AssertionError(f"mavplan fly did not finish in 900 s:\n{stdout[-3000:]}") from None
        for o in observers.values():
            o.stop()
        result = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, "")
        if proc.returncode != 0 and not allow_failure:
            raise AssertionError(f"mavplan fly exited {proc.returncode}:\n{stdout[-4000:]}")
        report = json.loads((out / "flight.json").read_text())
        for u in fleet.uavs:
            assert (out / f"{u.name}.tlog").stat().st_size > 10_000, f"{u.name}.tlog nearly empty"
        return judge(fleet, observers), report, result
    finally:
        for o in observers.values():
            if not o._stop.is_set():
                o.stop()
        stop_instances(instances)


def schedule_end(fleet, name: str) -> str:
    """An outage end (parse_outage syntax) 5 s of ``name``'s time after its last timed item became current."""
    u = next(x for x in fleet.uavs if x.name == name)
    return f"seq:{u.mission.timed_seqs[-1]}+5"


def run_fly_with_late_outages(cmd: list[str], timeout_s: float, relays: dict[str, FaultRelay],
                              late: dict[str, tuple[str, str]]) -> tuple[int, str]:
    """Run ``mavplan fly`` (``cmd``), reading its output as it comes; a UAV in ``late`` ({uav: (trigger text, end
    instant)}) gets an outage on its relay (``boot:NOW+1`` to the end instant, on its own clock) once a line
    holds its trigger text.  Killed after ``timeout_s`` wall seconds.  (exit status, the output)"""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    pending = dict(late)

    def read() -> None:
        assert proc.stdout is not None
        for ln in proc.stdout:
            lines.append(ln)
            for n, (trigger, end) in list(pending.items()):
                boot = relays[n].clock.boot_s
                if trigger in ln and boot is not None:
                    relays[n].outages.append(parse_outage(f"boot:{boot + 1.0:.1f},{end}"))
                    lines.append(f"[relay: {n}'s link silenced from vehicle time {boot + 1.0:.1f} s to {end}]\n")
                    del pending[n]

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        proc.wait(timeout=timeout_s)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        rc = -9
        lines.append(f"\n[mavplan fly did not finish in {timeout_s:.0f} s wall: killed]")
    reader.join(timeout=5.0)
    return rc, "".join(lines)


def figures(ev: dict, stdout: str) -> tuple[str, str]:
    """(one line per figure of a judged flight, those lines with the end of fly's output) for a test's messages."""
    lines = [f"start spread {ev['start_spread_s']:.2f} s"] + [
        f"{n}: clock error p95 {r['clock_error_m']['p95']:.1f} m, cross-track p95 {r['cross_track_m']['p95']:.1f} m, "
        f"arrival {r['arrival_error_s']} s" for n, r in ev["uavs"].items()]
    summary = "\n".join(lines)
    return summary, summary + "\n" + stdout[-2500:]
