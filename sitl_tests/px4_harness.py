"""Start PX4 SITL (SIH fixed wing) instances for a test, record them on their own link, stop them by PID.

``MAVPLAN_PX4`` names a PX4 SITL folder with ``bin/px4`` (and its ``px4-*``
command links) and ``etc/`` (the ROMFS with the airframe
``MAVPLAN_PX4_AIRFRAME``, default 10046, a SIH airplane tuned to fly missions).
Each instance runs in its own fresh working directory (absolute, created
first: px4 links ``etc`` into it and makes no parents), with its own ``-i N``
(chosen free by probing the UDP ports 18570+N, 14580+N and 14540+N, so
parallel runs do not collide), ``PX4_SIM_SPEED_FACTOR`` (>= 4) and the home
from the plan (``PX4_HOME_LAT/LON``; the airframe's home altitude stays at
sea level).

A PX4 folder copied without its symbolic links holds ``px4-*`` files that
are not executable: the start scripts then fail ("px4-param: Permission
denied", "no autostart file found").  :func:`px4_bin_dir` builds a folder of
proper links in the test's directory in that case.

Links of instance N (PX4 answers only the first address:port that sends to a
UDP link after boot):

* ``mavplan fly`` listens on the API link: ``udpin:127.0.0.1:14540+N`` (PX4
  sends there from boot; a restarted client on the same port is answered);
* the test's own recording, :class:`sitl_tests.harness.Observer`, sends to the
  ground-station link ``udpout:127.0.0.1:18570+N`` and is its first partner,
  since the test starts the instance.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import enu_to_geodetic
from sitl_tests.harness import Observer, judge, stop_instances


def px4_root() -> Path | None:
    """The PX4 SITL folder from ``MAVPLAN_PX4`` (None when unset)."""
    text = os.environ.get("MAVPLAN_PX4", "").strip()
    return Path(text).resolve() if text else None


def px4_bin_dir(root: Path, scratch: Path) -> Path:
    """``root/bin`` if its command links work, else a folder of links to ``root/bin/px4`` in ``scratch``."""
    bin_dir = root / "bin"
    probe = bin_dir / "px4-param"
    if probe.is_symlink() or (probe.is_file() and os.access(probe, os.X_OK)):
        return bin_dir
    links = scratch / "px4-bin"
    links.mkdir(parents=True, exist_ok=True)
    target = links / "px4"
    if not target.exists():
        target.symlink_to(bin_dir / "px4")
    for f in bin_dir.iterdir():
        link = links / f.name
        if f.name.startswith("px4-") and not link.exists():
            link.symlink_to(f if f.suffix == ".sh" else Path("px4"))
    return links


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_px4_instances(count: int, *, first: int = 0, last: int = 10) -> list[int]:
    """``count`` instance numbers whose UDP ports 18570+N, 14580+N and 14540+N are free now."""
    found = [n for n in range(first, last) if all(_udp_free(p + n) for p in (18570, 14580, 14540))][:count]
    if len(found) < count:
        raise RuntimeError(f"no {count} free PX4 instance numbers in {first}..{last - 1}")
    return found


@dataclass
class Px4Instance:
    number: int
    process: subprocess.Popen
    workdir: Path

    @property
    def sysid(self) -> int:
        return self.number + 1  # PX4 SITL: MAV_SYS_ID = instance + 1

    @property
    def url(self) -> str:
        """The link ``mavplan fly`` uses (API link, listened on)."""
        return f"udpin:127.0.0.1:{14540 + self.number}"

    @property
    def observer_url(self) -> str:
        """The test's own recording (ground-station link, sent to)."""
        return f"udpout:127.0.0.1:{18570 + self.number}"


def start_px4_instances(root: Path, scratch: Path, homes: list[tuple[float, float]], *, speed_factor: int = 4,
                        airframe: str | None = None) -> list[Px4Instance]:
    """One PX4 SIH process per home (lat, lon), each in ``scratch/px4_i<N>`` (fresh), stopped on any failure."""
    scratch = scratch.resolve()
    bin_dir = px4_bin_dir(root, scratch)
    airframe = airframe or os.environ.get("MAVPLAN_PX4_AIRFRAME", "10046")
    numbers = free_px4_instances(len(homes))
    out: list[Px4Instance] = []
    try:
        for n, (lat, lon) in zip(numbers, homes):
            wd = scratch / f"px4_i{n}"
            wd.mkdir(parents=True, exist_ok=False)
            env = dict(os.environ, PX4_SYS_AUTOSTART=airframe, PX4_SIMULATOR="sihsim",
                       PX4_SIM_SPEED_FACTOR=str(speed_factor), PX4_HOME_LAT=f"{lat:.7f}", PX4_HOME_LON=f"{lon:.7f}")
            env.pop("PX4_HOME_ALT", None)  # the tuned airframe's home is at sea level (TECS reference at boot)
            log = open(wd / "px4.log", "wb")  # noqa: SIM115 - owned by the process
            proc = subprocess.Popen([str(bin_dir / "px4"), "-d", "-i", str(n), str(root / "etc"), "-w", str(wd)],
                                    cwd=wd, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)
            out.append(Px4Instance(n, proc, wd))
        deadline = time.monotonic() + 30.0
        for inst in out:  # wait until the start script finished
            while b"Startup script returned successfully" not in (inst.workdir / "px4.log").read_bytes():
                if inst.process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"PX4 -i {inst.number} did not start (see {inst.workdir}/px4.log)")
                time.sleep(0.2)
    except BaseException:
        stop_px4_instances(out)
        raise
    return out


def stop_px4_instances(instances: list[Px4Instance]) -> None:
    """SIGTERM each PX4 process by its PID, SIGKILL after 5 s."""
    stop_instances(instances)


def fly_px4_and_judge(root: Path, planned: Path, tmp_path: Path, extra: list[str], *,
                      speed_factor: int = 4, home_alt_offset_m: float = 0.0) -> tuple[dict, dict, str]:
    """Start one PX4 per UAV, fly ``planned`` with ``mavplan fly``, judge from the observers; always stop PX4.

    ``home_alt_offset_m``: how far the simulators' home (at sea level) is above the plan's; the observers
    judge the tracks in the relative-altitude missions' own frame (the offset taken off)."""
    fleet = load_fleet_plan(planned)
    homes = []
    for u in fleet.uavs:
        lat, lon, _h = enu_to_geodetic(*u.home_enu, fleet.origin)
        homes.append((float(lat), float(lon)))
    instances = start_px4_instances(root, tmp_path / "sitl", homes, speed_factor=speed_factor)
    observers: dict[str, Observer] = {}
    try:
        for u, inst in zip(fleet.uavs, instances):  # first partner of each ground-station link
            observers[u.name] = Observer(inst.observer_url, fleet.origin, alt_offset_m=home_alt_offset_m).start()
        links = []
        for u, inst in zip(fleet.uavs, instances):
            links += ["--link", f"{u.name}={inst.url}"]
        out = tmp_path / "flight"
        try:
            proc = subprocess.run([sys.executable, "-m", "mavplan", "fly", str(planned), *links, "--no-live",
                                   "-o", str(out), *extra], capture_output=True, text=True, timeout=1200)
        except subprocess.TimeoutExpired as exc:
            raise AssertionError(f"mavplan fly did not finish in 1200 s:\n{str(exc.stdout)[-3000:]}") from None
        # PX4 completes the last waypoint NAV_ACC_RAD early: record on until both reached their ends
        time.sleep(40.0 / speed_factor)
        for o in observers.values():
            o.stop()
        assert proc.returncode == 0, f"mavplan fly exited {proc.returncode}:\n{proc.stdout[-4000:]}\n{proc.stderr[-2000:]}"
        report = json.loads((out / "flight.json").read_text())
        for u in fleet.uavs:
            assert (out / f"{u.name}.tlog").stat().st_size > 10_000, f"{u.name}.tlog nearly empty"
        for inst in instances:
            log = (inst.workdir / "px4.log").read_text(errors="replace")
            assert "unsupported MAV_FRAME" not in log, f"PX4 -i {inst.number} rejected a frame: see {inst.workdir}/px4.log"
        return judge(fleet, observers), report, proc.stdout
    finally:
        for o in observers.values():
            if not o._stop.is_set():
                o.stop()
        stop_px4_instances(instances)
