"""What a fleet flies: the plan's trajectories, its clock and the missions built from it.

The *fleet's clock* is the schedule's: ``t = 0`` when every UAV passes its
start point ``q_u[0]``, waypoint ``q_u[n]`` at ``t = n * dt`` (slot length
``dt``), the end ``q_u[N]`` at ``T = N * dt``.  Between waypoints the plan
moves in a straight line at constant speed, so the planned position at any
``t`` is the linear interpolation of the trajectory (:meth:`UavPlan.position_at`).

Progress along a trajectory is measured as *arc length* ``s`` (m) along its
3-D polyline: the plan is at ``s_plan(t)``, the UAV at the arc length of its
nearest point on the polyline (searched near where the plan is, so a track
that crosses itself is not mistaken), and the *along-track clock error*
``s_plan(t) - s_uav`` (m; positive: the UAV is behind) divided by the planned
ground speed is the clock error in seconds.  Units: ENU metres around the
scenario origin, seconds, m/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavplan.errors import InputError, Problem
from mavplan.geodesy import GeodeticOrigin
from mavplan.mission.builder import BuiltMission, build_vehicle_plans
from mavplan.mission.items import Firmware


@dataclass(frozen=True)
class LinkTarget:
    """Where one UAV's autopilot is reached: pymavlink URL, MAVLink system and component id."""

    url: str
    sysid: int | None
    compid: int | None = None


@dataclass
class UavPlan:
    """One UAV's part of the plan: its trajectory on the fleet's clock and its built mission."""

    name: str
    index: int
    trajectory: np.ndarray  # (N+1, 3) ENU m, q_u[n] at t = n * dt
    slot_s: float
    mission: BuiltMission
    home_enu: np.ndarray  # (3,) m
    link: LinkTarget | None

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.trajectory, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._arc_int = np.concatenate([[0.0], np.cumsum(self.slot_s * (self._cum[:-1] + seg / 2))])  # m s at n dt

    @property
    def horizon_s(self) -> float:
        """T = N * dt (s)."""
        return (len(self.trajectory) - 1) * self.slot_s

    @property
    def length_m(self) -> float:
        return float(self._cum[-1])

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(len(self.trajectory)) * self.slot_s

    def position_at(self, t: float) -> np.ndarray:
        """Planned ENU position (m) at fleet time ``t`` (s), clamped to [0, T]."""
        x = np.clip(t / self.slot_s, 0.0, len(self.trajectory) - 1)
        i = min(int(x), len(self.trajectory) - 2)
        f = x - i
        return (1 - f) * self.trajectory[i] + f * self.trajectory[i + 1]

    def arc_at(self, t: float) -> float:
        """Planned arc length (m) reached at fleet time ``t``."""
        return float(np.interp(t / self.slot_s, np.arange(len(self._cum)), self._cum))

    def arc_integral(self, t: float) -> float:
        """``int_0^t s_plan(tau) dtau`` (m s), exact for the piecewise-linear arc; s is 0 before 0 and L after T."""
        dt = self.slot_s
        if t <= 0:
            return 0.0
        n_slots = len(self._cum) - 1
        if t >= n_slots * dt:
            return float(self._arc_int[-1] + self._cum[-1] * (t - n_slots * dt))
        n = int(t // dt)
        f = t / dt - n
        seg_n = self._cum[n + 1] - self._cum[n]
        return float(self._arc_int[n] + dt * (self._cum[n] * f + seg_n * f * f / 2))

    def arcs_at(self, times) -> np.ndarray:
        """:meth:`arc_at` for an array of fleet times (s), clamped to [0, T]."""
        return np.interp(np.asarray(times, dtype=float) / self.slot_s, np.arange(len(self._cum)), self._cum)

    def speed_at(self, t: float) -> float:
        """Planned ground speed (m/s) of the slot flown at ``t`` (3-D, along the polyline)."""
        n = int(np.clip(t // self.slot_s, 0, len(self.trajectory) - 2))
        return float((self._cum[n + 1] - self._cum[n]) / self.slot_s)

    def course_at(self, t: float) -> np.ndarray:
        """Unit 3-D direction of the planned segment flown at ``t``."""
        n = int(np.clip(t // self.slot_s, 0, len(self.trajectory) - 2))
        d = self.trajectory[n + 1] - self.trajectory[n]
        norm = float(np.linalg.norm(d))
        return d / norm if norm > 0 else np.array([1.0, 0.0, 0.0])

    def locate(self, p, t_hint: float, window_s: float = 30.0) -> tuple[float, float]:
        """(arc length m, distance m) of the point of the planned polyline nearest to ``p``.

        Only segments within ``window_s`` of ``t_hint`` on the plan's clock are
        searched, so a track crossing itself is never matched to its other pass.
        """
        p = np.asarray(p, dtype=float)
        n_max = len(self.trajectory) - 2
        lo = int(np.clip((t_hint - window_s) // self.slot_s, 0, n_max))
        hi = int(np.clip((t_hint + window_s) // self.slot_s, 0, n_max))
        a = self.trajectory[lo : hi + 1]
        b = self.trajectory[lo + 1 : hi + 2]
        d = b - a
        ll = np.maximum(np.sum(d * d, axis=1), 1e-12)
        f = np.clip(np.sum((p - a) * d, axis=1) / ll, 0.0, 1.0)
        near = a + f[:, None] * d
        dist = np.linalg.norm(near - p, axis=1)
        k = int(np.argmin(dist))
        return float(self._cum[lo + k] + f[k] * np.sqrt(ll[k])), float(dist[k])

    def time_of_arc(self, s: float) -> float:
        """Fleet time (s) at which the plan reaches arc length ``s``."""
        return float(np.interp(s, self._cum, np.arange(len(self._cum)))) * self.slot_s


@dataclass
class FleetPlan:
    """Everything ``mavplan fly`` needs from ``mavplan plan``'s output."""

    source: Path
    scenario: object  # mavplan.scenario.Scenario
    solution: object  # mavplan.solution.Solution
    uavs: list[UavPlan]
    firmware: Firmware

    @property
    def origin(self) -> GeodeticOrigin:
        return self.scenario.origin  # type: ignore[attr-defined]

    @property
    def d_min(self) -> float:
        return float(self.scenario.limits.d_min)  # type: ignore[attr-defined]

    @property
    def horizon_s(self) -> float:
        return max(u.horizon_s for u in self.uavs)


def load_fleet_plan(path: str | Path, *, links: dict[str, str] | None = None) -> FleetPlan:
    """Read DIR (holding solution.json) or a solution.json and build each UAV's mission.

    ``links`` (``--link NAME=URL``) override the scenario's ``uavs[i].link``;
    a UAV with neither is bad input.  Raises :class:`InputError` naming the key.
    """
    from mavplan.link.connection import normalize_url
    from mavplan.solution import read_solution, scenario_of

    p = Path(path)
    solution_path = p / "solution.json" if p.is_dir() else p
    if not solution_path.is_file():
        raise InputError(Problem("DIR", str(path), "a directory written by `mavplan plan` (holding solution.json) or a solution.json"))
    solution = read_solution(solution_path)
    scenario = scenario_of(solution, source=str(solution_path))
    links = dict(links or {})
    unknown = sorted(set(links) - set(scenario.uav_names))
    problems = [Problem("--link", name, f"one of the plan's UAVs {list(scenario.uav_names)}") for name in unknown]
    firmware = Firmware(scenario.vehicle.firmware)
    built = build_vehicle_plans(solution, scenario)  # each UAV its own firmware (uavs[i].firmware: mixed fleets)
    uavs: list[UavPlan] = []
    for u, (name, mission) in enumerate(zip(scenario.uav_names, built)):
        target: LinkTarget | None = None
        if name in links:
            text, sysid = _split_sysid(links[name], name, problems)
            target = LinkTarget(normalize_url(text, option=f"--link {name}"), sysid, None)
            known = scenario.uav_links[u]
            if known is not None and sysid is None:
                target = LinkTarget(target.url, known.sysid, known.compid)
        elif scenario.uav_links[u] is not None:
            known = scenario.uav_links[u]
            target = LinkTarget(normalize_url(known.url, option=f"uavs[{name}].link.url"), known.sysid, known.compid)
        else:
            problems.append(Problem(f"uavs[{name}].link", None, "a link in the scenario or --link NAME=URL"))
        uavs.append(UavPlan(name=name, index=u, trajectory=np.asarray(solution.trajectories[u], dtype=float),
                            slot_s=float(solution.slot_s), mission=mission,
                            home_enu=np.asarray(scenario.uav_homes[u], dtype=float), link=target))
    problems += _shared_link_problems(uavs)
    if problems:
        raise InputError(problems)
    return FleetPlan(source=solution_path, scenario=scenario, solution=solution, uavs=uavs, firmware=firmware)


def _split_sysid(text: str, name: str, problems: list[Problem]) -> tuple[str, int | None]:
    """``URL@SYSID`` -> (URL, SYSID); a plain URL -> (URL, None)."""
    url, at, sysid_text = text.rpartition("@")
    if not at:
        return text, None
    if sysid_text.isdigit() and 1 <= int(sysid_text) <= 255:
        return url, int(sysid_text)
    problems.append(Problem(f"--link {name}", text, "URL or URL@SYSID with a MAVLink system id 1..255"))
    return url, None


def _shared_link_problems(uavs: list[UavPlan]) -> list[Problem]:
    """UAVs reached on one link (one ground-station port for several vehicles) need distinct system ids."""
    by_url: dict[str, list[UavPlan]] = {}
    for u in uavs:
        if u.link is not None:
            by_url.setdefault(u.link.url, []).append(u)
    problems = []
    for url, sharing in by_url.items():
        if len(sharing) < 2:
            continue
        sysids = [u.link.sysid for u in sharing if u.link is not None]
        if None in sysids or len(set(sysids)) < len(sysids):
            names = ", ".join(f"{u.name} (system {u.link.sysid if u.link else None})" for u in sharing)
            problems.append(Problem(
                "--link", f"{url} for {names}",
                "a distinct system id per UAV on a shared link: --link NAME=URL@SYSID or uavs[i].link.sysid",
            ))
    return problems
