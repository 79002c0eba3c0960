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
:class:`mavplan.fly.vehicle.BootClock` maps every instance onto one timeline.
"""

from __future__ import annotations

import json
import os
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
from mavplan.fly.vehicle import BootClock
from mavplan.geodesy import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu
from mavplan.link.connection import mavlink, open_connection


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
                    *, speedup: int = 5, sysids: list[int] | None = None, first: int = 0) -> list[Instance]:
    """One ArduPlane process per home (lat, lon, alt AMSL), each in ``root/I<N>``."""
    sysids = sysids or list(range(1, len(homes) + 1))
    extra = root / "extra.parm"
    root.mkdir(parents=True, exist_ok=True)
    extra.write_text("LOG_BITMASK 0\n")
    numbers = free_instances(len(homes), first=first)
    out = []
    try:
        for n, sysid, (lat, lon, alt) in zip(numbers, sysids, homes):
            wd = root / f"I{n}"
            wd.mkdir(parents=True, exist_ok=True)
            cmd = [str(binary), "--model", "plane", "--defaults", f"{defaults},{extra}", "-I", str(n),
                   "--sysid", str(sysid), "--speedup", str(speedup), "--wipe", "--home", f"{lat},{lon},{alt},353"]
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


def stop_instances(instances: list[Instance]) -> None:
    """SIGTERM each process by its PID, SIGKILL after 5 s."""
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
    boot_s: list[float] = field(default_factory=list)
    enu: list[np.ndarray] = field(default_factory=list)
    clock: BootClock = field(default_factory=lambda: BootClock(window_s=1e9))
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
            e, n, u = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, self.origin)
            self.boot_s.append(b)
            self.enu.append(np.array([float(e), float(n), float(u)]))
            self.clock.add(wall, b)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._conn.close()

    def track(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.boot_s), np.array(self.enu)


def judge(fleet, observers: dict[str, Observer]) -> dict:
    """Evaluate the flight from the observers' recordings on one timeline (see the module docstring)."""
    rate = float(np.mean([o.clock.rate for o in observers.values()]))
    common, passes = {}, {}
    for u in fleet.uavs:
        o = observers[u.name]
        boot, pos = o.track()
        c = np.array([o.clock.wall_at(b) for b in boot]) * rate  # common seconds (vehicle-rate)
        common[u.name] = (c, pos)
        q = u.trajectory
        passes[u.name] = crossing_time(c, pos, q[0], q[1] - q[0])
    assert all(p is not None for p in passes.values()), f"a UAV never passed its start point: {passes}"
    t0 = float(np.mean(list(passes.values())))
    tracks = {n: (c - t0, pos) for n, (c, pos) in common.items()}
    ev = evaluate_fleet(fleet, tracks)
    ev.pop("flown")
    ev["start_passes_s"] = {n: p - t0 for n, p in passes.items()}
    ev["start_spread_s"] = max(passes.values()) - min(passes.values())
    return ev


def fly_and_judge(arduplane: tuple[Path, Path], planned: Path, tmp_path: Path, extra: list[str], *, speedup: int = 5,
                  allow_failure: bool = False) -> tuple[dict, dict, subprocess.CompletedProcess]:
    """Start one simulator per UAV of ``planned``, run ``mavplan fly`` on them (a subprocess), and judge the
    flight from the observers' own recordings (:func:`judge`); the simulators are stopped in any case."""
    fleet = load_fleet_plan(planned)
    homes = []
    for u in fleet.uavs:
        lat, lon, h = enu_to_geodetic(*u.home_enu, fleet.origin)
        homes.append((float(lat), float(lon), float(h)))
    binary, defaults = arduplane
    sysids = [u.link.sysid or i + 1 for i, u in enumerate(fleet.uavs)]  # type: ignore[union-attr]
    instances = start_instances(binary, defaults, tmp_path / "sitl", homes, speedup=speedup, sysids=sysids)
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
            observers[u.name] = Observer(inst.observer_url, fleet.origin).start()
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
