"""Random scenarios and flight conditions for the flight campaign (bench/fly_campaign.py); pure, seeded.

A :class:`Draw` is one flight nobody tuned for: a scenario (the
``scenario.yaml`` document of docs/scenario.md, for ``mavplan plan``) and the
:class:`Conditions` it is flown in.  Everything comes from
``numpy.random.default_rng([seed, index, firmware, max_uavs])``, so a draw is
reproduced from its numbers alone and a new seed gives new flights.

What is drawn (lengths m, speeds m/s, times s unless named):

* two to ``max_uavs`` (at most four) fixed wings, each on a straight initial
  path of ``horizon`` s (100-160 s in 2-s slots: a SITL flight of a few
  minutes) at a ground speed inside the firmware's band;
* the geometry: uav1 and uav2 pass within 100-300 m of each other (their
  horizontal closest approach on the straight paths flown on the plan's
  clock), ``crossing`` (30-150 deg apart), ``parallel`` or ``head-on``; any
  further UAV crosses the area elsewhere, at least 1.5 d_min from all;
* homes ``shared`` (one take-off point for all, 150-500 m from the starts) or
  ``apart`` (one each, behind its own start, at least 100 m apart): with the
  start heading this places the holds (the mission builder puts each hold on
  the lead-in behind its start) beside, behind or across the homes;
* ground terminals (two or three per UAV beside its path) and one to three
  jammers (radius 30-60 m, beside a path), d_min 40, 50 or 60 m, planned with
  ``vehicle.separation_margin`` :data:`SEPARATION_MARGIN_M` (every pair at least
  d_min + 20 m apart in the plan, room for both aircraft's tracking error; the
  flight is still judged against d_min);
* the conditions: wind 0-6 m/s from any direction with 0-1.5 m/s turbulence
  (ArduPlane's SIM_WIND_*, planned for with ``vehicle.wind_max`` 7.5 m/s,
  gusts included; PX4's SIH has no wind model: none), a home altitude
  0-30 m above or below the plan's per UAV (PX4: one for all, as its SIH home
  is at sea level for every instance and the plan's origin moves instead),
  launch delays (0-40 vehicle s before a UAV can arm, the first at 0) and a
  one-way link latency per UAV (0-100 wall ms).

The lead-in lengths follow from the drawn speeds (the builder's lead-in time
is the same for every UAV); bench/fly_campaign.py reports them from the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Firmware names of the draws and the number mixed into the seed.
FIRMWARE_CODE = {"ardupilot": 1, "px4": 2}
#: Closest approach (m, horizontal) of the close pair's straight paths.
CLOSE_PAIR_M = (100.0, 300.0)
#: Horizons (s) drawn; slots of 2 s.
HORIZONS_S = (100.0, 120.0, 140.0, 160.0)
SLOT_S = 2.0
D_MIN_M = (40.0, 50.0, 60.0)
WIND_MAX_M_S = 6.0
TURBULENCE_MAX_M_S = 1.5
#: vehicle.wind_max of the ArduPlane draws' scenarios (m/s): the strongest wind they are flown in, gusts included.
#: Until stop 25 the plans said 6, the steady wind alone: flight ap-2480-4 met 5.5 m/s with 1.1 m/s of turbulence
#: on a leg planned at the band's top (1.066 x 30 - 6 m/s), its keeper ran out of airspeed and fell 44 m behind.
PLAN_WIND_MAX_M_S = WIND_MAX_M_S + TURBULENCE_MAX_M_S
#: vehicle.separation_margin of every draw (m): the plans keep each pair d_min + this apart.  In the kept
#: recordings (39 ArduPlane pairs of 23 flights, seeds 2412-2414; 24 PX4 pairs of 24 flights, seeds 2412-2417) a pair's closest approach
#: in flight fell at most 13.2 m (ArduPlane, in 0-6 m/s wind) and 7.9 m (PX4 SIH) below the planned one.
SEPARATION_MARGIN_M = 20.0
HOME_OFFSET_MAX_M = 30.0
LAUNCH_DELAY_MAX_S = 40.0
LATENCY_MAX_MS = 100.0
JAMMER_MARGIN_M = 15.0


@dataclass(frozen=True)
class Airframe:
    """What one firmware's draws share: its SITL's origin, flight band and the scenario's ``vehicle`` block."""

    firmware: str
    origin: tuple[float, float, float]  # lat, lon deg, alt m AMSL of the simulator's home
    v_min: float
    v_max: float
    h_min: float
    h_max: float
    path_speed: tuple[float, float]  # ground speed of the straight initial paths (inside the band)
    vehicle: dict
    wind: bool  # does the simulator model wind


ARDUPLANE = Airframe(
    firmware="ardupilot", origin=(-35.363261, 149.165230, 584.0), v_min=14.0, v_max=26.0, h_min=80.0, h_max=150.0,
    path_speed=(19.0, 23.0), wind=True,  # inside the band the wind leaves: 1.066 x 10 + 7.5 = 18.16 .. 1.066 x 30 - 7.5 = 24.48
    vehicle={"firmware": "ardupilot", "type": "plane", "cruise_speed": 20.0, "airspeed_min": 10.0,
             "airspeed_max": 30.0, "max_bank_deg": 45.0, "max_climb_rate": 5.0, "groundspeed_ratio": 1.066,
             "wind_max": PLAN_WIND_MAX_M_S, "separation_margin": SEPARATION_MARGIN_M, "takeoff_alt": 50.0, "end": "loiter"},
)
PX4 = Airframe(
    firmware="px4", origin=(47.397742, 8.545594, 0.0), v_min=11.0, v_max=19.0, h_min=80.0, h_max=140.0,
    path_speed=(13.0, 17.0), wind=False,
    vehicle={"firmware": "px4", "type": "plane", "cruise_speed": 15.0, "airspeed_min": 10.0, "airspeed_max": 20.0,
             "max_bank_deg": 40.0, "max_climb_rate": 4.0, "groundspeed_ratio": 1.0,
             "separation_margin": SEPARATION_MARGIN_M, "takeoff_alt": 40.0, "end": "land"},
)
AIRFRAMES = {"ardupilot": ARDUPLANE, "px4": PX4}


@dataclass(frozen=True)
class Conditions:
    """The air and the field a draw is flown in (per-UAV tuples in the scenario's UAV order)."""

    wind_m_s: float
    wind_from_deg: float  # where the wind comes from, deg (SIM_WIND_DIR)
    turbulence_m_s: float
    home_alt_offset_m: tuple[float, ...]  # vehicle's home altitude minus the plan's home altitude, m
    launch_delay_s: tuple[float, ...]  # vehicle seconds a UAV is later ready to arm than the earliest
    latency_ms: tuple[float, ...]  # one-way link delay, wall ms

    def describe(self) -> str:
        """One short line: wind, home offsets, delays, latencies."""
        offs = "/".join(f"{h:+.0f}" for h in self.home_alt_offset_m)
        delays = "/".join(f"{d:.0f}" for d in self.launch_delay_s)
        lat = "/".join(f"{ms:.0f}" for ms in self.latency_ms)
        return (f"wind {self.wind_m_s:.1f}@{self.wind_from_deg:.0f} t{self.turbulence_m_s:.1f} "
                f"home {offs} m delay {delays} s lat {lat} ms")


@dataclass(frozen=True)
class Draw:
    """One campaign flight: the scenario document, its conditions and how it was laid out."""

    seed: int
    index: int
    firmware: str
    scenario: dict
    conditions: Conditions
    pattern: str  # crossing, parallel or head-on (uav1 and uav2)
    homes: str  # shared or apart
    closest_m: float  # horizontal closest approach of uav1 and uav2 on their straight paths (m)

    @property
    def label(self) -> str:
        return f"{self.seed}-{self.index}"

    @property
    def uav_count(self) -> int:
        return len(self.scenario["uavs"])

    @property
    def horizon_s(self) -> float:
        return float(self.scenario["time"]["horizon"])

    @property
    def d_min_m(self) -> float:
        return float(self.scenario["limits"]["d_min"])


def closest_approach(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, t_end: float) -> float:
    """Smallest horizontal distance (m) of two points moving p + v t over 0 <= t <= t_end."""
    dp = (np.asarray(p1, float) - np.asarray(p0, float))[:2]
    dv = (np.asarray(v1, float) - np.asarray(v0, float))[:2]
    vv = float(dv @ dv)
    t = 0.0 if vv < 1e-12 else min(max(-float(dp @ dv) / vv, 0.0), t_end)
    return float(np.linalg.norm(dp + t * dv))


def _unit(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), math.sin(theta)])


def _paths(rng: np.random.Generator, af: Airframe, n: int, horizon: float, d_min: float):
    """(starts, ends, pattern, closest) of ``n`` straight paths, uav1/uav2 the close pair (None if a try failed)."""
    speeds = rng.uniform(*af.path_speed, size=n)
    pattern = str(rng.choice(["crossing", "parallel", "head-on"], p=[0.5, 0.25, 0.25]))
    theta0 = rng.uniform(0.0, 2 * math.pi)
    if pattern == "crossing":
        delta = rng.uniform(math.radians(30), math.radians(150)) * rng.choice([-1.0, 1.0])
    else:
        delta = 0.0 if pattern == "parallel" else math.pi
    thetas = [theta0, theta0 + delta]
    tau = rng.uniform(0.35, 0.65) * horizon  # when the pair is closest
    v = [speeds[0] * _unit(thetas[0]), speeds[1] * _unit(thetas[1])]
    w = v[1] - v[0]
    n_hat = np.array([-w[1], w[0]]) / np.linalg.norm(w) if np.linalg.norm(w) > 1e-6 else _unit(theta0 + math.pi / 2)
    rho = rng.uniform(*CLOSE_PAIR_M)
    at = [np.zeros(2), rho * n_hat * rng.choice([-1.0, 1.0])]  # positions at time tau
    taus = [tau, tau]
    floor = max(1.5 * d_min, 100.0)
    for _ in range(2, n):
        for _attempt in range(200):
            th = rng.uniform(0.0, 2 * math.pi)
            vel = speeds[len(v)] * _unit(th)
            r, phi = 700.0 * math.sqrt(rng.uniform()), rng.uniform(0.0, 2 * math.pi)
            point, t_pass = r * _unit(phi), rng.uniform(0.2, 0.8) * horizon
            ok = all(closest_approach(point - t_pass * vel, vel, at[k] - taus[k] * v[k], v[k], horizon) >= floor
                     for k in range(len(v)))
            if ok:
                v.append(vel)
                at.append(point)
                taus.append(t_pass)
                break
        else:
            return None
    starts = np.array([at[k] - taus[k] * v[k] for k in range(n)])
    ends = starts + horizon * np.array(v)
    for pts in (starts, ends):
        for i in range(n):
            for j in range(i + 1, n):
                if np.linalg.norm(pts[i] - pts[j]) < max(2 * d_min, 200.0):
                    return None
    closest = closest_approach(starts[0], v[0], starts[1], v[1], horizon)
    shift = np.vstack([starts, ends]).mean(axis=0)
    return starts - shift, ends - shift, pattern, closest


def _homes(rng: np.random.Generator, starts: np.ndarray, ends: np.ndarray) -> tuple[str, list[np.ndarray]]:
    """("shared" | "apart", one home per UAV, ENU horizontal m)."""
    n = len(starts)
    if rng.uniform() < 0.5:
        home = starts.mean(axis=0) + rng.uniform(150.0, 500.0) * _unit(rng.uniform(0.0, 2 * math.pi))
        return "shared", [home] * n
    for _attempt in range(200):
        homes = []
        for s, e in zip(starts, ends):
            d = (e - s) / np.linalg.norm(e - s)
            lateral = np.array([-d[1], d[0]])
            homes.append(s - rng.uniform(200.0, 600.0) * d + rng.uniform(-250.0, 250.0) * lateral)
        if all(np.linalg.norm(homes[i] - homes[j]) >= 100.0 for i in range(n) for j in range(i + 1, n)):
            return "apart", homes
    raise RuntimeError("no home layout with homes 100 m apart in 200 tries")


def _r(x: float) -> float:
    return round(float(x), 1)


def draw(seed: int, index: int, firmware: str = "ardupilot", *, max_uavs: int = 4) -> Draw:
    """Draw ``index`` of campaign ``seed`` for ``firmware`` (``ardupilot`` or ``px4``), 2..``max_uavs`` UAVs."""
    if firmware not in AIRFRAMES:
        raise ValueError(f"firmware: got {firmware!r}, expected one of {sorted(AIRFRAMES)}")
    if not 2 <= max_uavs <= 4:
        raise ValueError(f"max_uavs: got {max_uavs}, expected 2..4")
    af = AIRFRAMES[firmware]
    rng = np.random.default_rng([seed, index, FIRMWARE_CODE[firmware], max_uavs])
    n = int(rng.integers(2, max_uavs + 1))
    horizon = float(rng.choice(HORIZONS_S))
    d_min = float(rng.choice(D_MIN_M))
    for _attempt in range(100):
        paths = _paths(rng, af, n, horizon, d_min)
        if paths is not None:
            break
    else:
        raise RuntimeError(f"draw {seed}/{index}: no path layout in 100 tries")
    starts, ends, pattern, closest = paths
    layout, homes = _homes(rng, starts, ends)
    lo, hi = af.h_min + 15.0, af.h_max - 15.0
    z_start, z_end = rng.uniform(lo, hi, size=n), rng.uniform(lo, hi, size=n)

    gts: list[dict] = []
    for u in range(n):
        d = (ends[u] - starts[u]) / np.linalg.norm(ends[u] - starts[u])
        lateral = np.array([-d[1], d[0]])
        for _ in range(int(rng.integers(2, 4))):
            f, off = rng.uniform(0.15, 0.85), rng.uniform(60.0, 400.0) * rng.choice([-1.0, 1.0])
            p = starts[u] + f * (ends[u] - starts[u]) + off * lateral
            gts.append({"name": f"gt{len(gts) + 1}", "position": [_r(p[0]), _r(p[1]), 0.0]})
    jammers: list[dict] = []
    for j in range(int(rng.integers(1, 4))):
        u = int(rng.integers(0, n))
        d = (ends[u] - starts[u]) / np.linalg.norm(ends[u] - starts[u])
        f, off = rng.uniform(0.2, 0.8), rng.uniform(80.0, 500.0) * rng.choice([-1.0, 1.0])
        p = starts[u] + f * (ends[u] - starts[u]) + off * np.array([-d[1], d[0]])
        jammers.append({"name": f"j{j + 1}", "position": [_r(p[0]), _r(p[1]), 0.0],
                        "radius": _r(rng.uniform(30.0, 60.0)), "power": round(float(rng.uniform(0.2, 0.5)), 2)})

    if af.wind:
        wind = (_r(rng.uniform(0.0, WIND_MAX_M_S)), _r(rng.uniform(0.0, 360.0)), _r(rng.uniform(0.0, TURBULENCE_MAX_M_S)))
        offsets = tuple(_r(rng.uniform(0.0, HOME_OFFSET_MAX_M) * rng.choice([-1.0, 1.0])) for _ in range(n))
    else:
        wind = (0.0, 0.0, 0.0)
        offsets = (_r(rng.uniform(0.0, HOME_OFFSET_MAX_M) * rng.choice([-1.0, 1.0])),) * n
    delays = rng.uniform(0.0, LAUNCH_DELAY_MAX_S, size=n)
    delays -= delays.min()
    conditions = Conditions(wind_m_s=wind[0], wind_from_deg=wind[1], turbulence_m_s=wind[2],
                            home_alt_offset_m=offsets, launch_delay_s=tuple(_r(d) for d in delays),
                            latency_ms=tuple(_r(ms) for ms in rng.uniform(0.0, LATENCY_MAX_MS, size=n)))

    lat, lon, alt = af.origin
    if not af.wind:  # PX4: every SIH home is at the airframe's altitude; the plan's origin moves instead
        alt = alt - offsets[0]
    uavs = []
    for u in range(n):
        entry: dict = {"name": f"uav{u + 1}", "start": [_r(starts[u][0]), _r(starts[u][1]), _r(z_start[u])],
                       "end": [_r(ends[u][0]), _r(ends[u][1]), _r(z_end[u])]}
        if layout == "apart":
            entry["home"] = [_r(homes[u][0]), _r(homes[u][1]), 0.0]
        uavs.append(entry)
    vehicle = dict(af.vehicle)
    vehicle["home"] = [_r(homes[0][0]), _r(homes[0][1]), 0.0]
    scenario = {
        "version": 1,
        "name": f"campaign_{firmware}_{seed}_{index}",
        "origin": {"lat": lat, "lon": lon, "alt_amsl": alt},
        "time": {"horizon": horizon, "slot": SLOT_S},
        "limits": {"v_max": af.v_max, "v_min": af.v_min, "h_min": af.h_min, "h_max": af.h_max, "d_min": d_min,
                   "jammer_margin": JAMMER_MARGIN_M, "turn_max_deg": 20.0, "climb_max_deg": 8.0},
        "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "bandwidth_hz": 1.0, "beta0_db": -30.0},
        "uavs": uavs,
        "ground_terminals": gts,
        "jammers": jammers,
        "solver": {"tolerance": 1.0e-3, "max_iterations": 10, "sca_steps": 3},
        "vehicle": vehicle,
    }
    return Draw(seed=seed, index=index, firmware=firmware, scenario=scenario, conditions=conditions,
                pattern=pattern, homes=layout, closest_m=round(closest, 1))


def draws(seed: int, count: int, firmware: str = "ardupilot", *, max_uavs: int = 4, first: int = 0) -> list[Draw]:
    """Draws ``first .. first + count - 1`` of campaign ``seed``."""
    return [draw(seed, i, firmware, max_uavs=max_uavs) for i in range(first, first + count)]


def seed_from_commit(sha: str) -> int:
    """A campaign seed from a git commit hash (its first 8 hex digits), so CI flies a new draw per commit."""
    text = sha.strip()[:8]
    if len(text) < 8 or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise ValueError(f"commit: got {sha!r}, expected a hexadecimal git hash of at least 8 digits")
    return int(text, 16)
