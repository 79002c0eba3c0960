"""One small campaign draw per firmware in real SITL, seeded from the commit (bench/fly_campaign.py's flights).

Each CI run flies draw 0 of the seed taken from ``git rev-parse HEAD`` (its
first 8 hex digits; ``MAVPLAN_CAMPAIGN_SEED`` overrides it): two fixed wings,
a random layout and random conditions (sitl_tests/campaign/draws.py), in
ArduPlane SITL (``MAVPLAN_ARDUPLANE``, speed-up 5) and in PX4 SIH
(``MAVPLAN_PX4``, speed factor 4).  Skipped, with the reason, when the
variable is unset; a variable that names no simulator is a failure.

The flight is bounded by ``BOUND_S`` wall seconds (and stopped early once both
UAVs have held 8 circles without a start); the simulators are stopped by PID.
What is asserted, from the flight's own tlogs (sitl_tests/campaign/run.py):

* it starts: every UAV passes its start point, within ``START_CIRCLES``
  hold circles of the last one holding (the target is 3);
* it is not aborted on a false alarm, and it is flown to its end;
* the separation in the timed part is never below ``SEPARATION_SHARE`` of d_min (0.8; the draws plan
  every pair d_min + 20 m apart, ``vehicle.separation_margin``, so that the bench's target, d_min itself,
  holds against flown shortfalls of up to 13.2 m; this bound leaves room for a loaded machine, as the
  others do, and the abort's hard minimum is d_min / 2);
* the targets with room for one flight on a loaded machine (as
  sitl_tests/test_fly_fleet.py): cross-track p95 40 m, clock error p95 60 m,
  arrival within 5 s, start spread 2 s (the bench's targets: 15 m, 30 m, 2 s, 1 s).

Run them holding the SITL lock: ``flock /tmp/mavplan-sitl.lock python -m pytest sitl_tests/test_fly_campaign.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_tests.campaign.draws import draw, seed_from_commit
from sitl_tests.campaign.run import environment_paths, fly_draw, sitl_available

ROOT = Path(__file__).resolve().parents[1]
BOUND_S = 240.0
START_CIRCLES = 4.0
SEPARATION_SHARE = 0.8
BOUNDS = {"cross_track_p95_m": 40.0, "clock_error_p95_m": 60.0, "arrival_s": 5.0, "start_spread_s": 2.0}
SPEED = {"arduplane": 5.0, "px4": 4.0}
FIRMWARE = {"arduplane": "ardupilot", "px4": "px4"}
VARIABLE = {"arduplane": "MAVPLAN_ARDUPLANE", "px4": "MAVPLAN_PX4"}


def commit_seed() -> int:
    """The campaign seed of this checkout: MAVPLAN_CAMPAIGN_SEED, else from HEAD's hash."""
    text = os.environ.get("MAVPLAN_CAMPAIGN_SEED", "").strip()
    if text:
        return int(text)
    sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return seed_from_commit(sha)


def where_it_went_wrong(work: Path) -> str:
    """For a failing flight: the end of ``mavplan fly``'s output (its own judgement) and the flight's timeline
    on the fleet's clock (bench/campaign_timeline.py every 10 plan seconds: speeds, commands, mission item,
    along-track, cross-track and clock errors), so CI's log says where the plan was lost."""
    log = work / "fly.log"
    tail = "\n".join(log.read_text(errors="replace").splitlines()[-25:]) if log.exists() else "(no fly.log)"
    try:
        out = subprocess.run([sys.executable, str(ROOT / "bench" / "campaign_timeline.py"), "--every", "10", str(work)],
                             capture_output=True, text=True, timeout=120)
        timeline = out.stdout + out.stderr
    except subprocess.TimeoutExpired:
        timeline = "(the timeline took longer than 120 s)"
    return f"--- mavplan fly, last lines:\n{tail}\n--- timeline:\n{timeline}"


@pytest.mark.timeout(BOUND_S + 180)
@pytest.mark.parametrize("backend", ["arduplane", "px4"])
def test_a_drawn_flight_starts_and_flies_to_its_end_in_real_sitl(backend: str, tmp_path: Path):
    if not os.environ.get(VARIABLE[backend], "").strip():
        pytest.skip(f"{VARIABLE[backend]} is not set; see sitl_tests/README.md")
    why = sitl_available(backend)
    if why is not None:
        pytest.fail(why)
    seed = commit_seed()
    d = draw(seed, 0, FIRMWARE[backend], max_uavs=2)
    arduplane, px4 = environment_paths()
    row = fly_draw(d, backend, tmp_path, speedup=SPEED[backend], bound_s=BOUND_S, arduplane=arduplane, px4=px4)
    text = (f"seed {seed} draw 0 ({d.pattern}, homes {d.homes}, {d.conditions.describe()}): {row['outcome']} "
            f"{row['reason'] or ''}; start {row['start_circles']} circles, xt p95 {row['cross_track_p95_m']}, "
            f"clock p95 {row['clock_error_p95_m']}, arrival {row['arrival_error_s']}, spread {row['start_spread_s']}, "
            f"separation {row['min_separation_m']} (d_min {d.d_min_m:g}); logs {tmp_path}")
    print("\n" + text)
    try:
        _check(row, d.d_min_m, text)
    except AssertionError as exc:  # only a failing flight pays for its diagnosis
        raise AssertionError(f"{exc}\n{where_it_went_wrong(Path(row['work']))}") from None


def _check(row: dict, d_min_m: float, text: str) -> None:
    """The flight's assertions (module docstring): started, flown to its end, and within the bounds."""
    assert row["outcome"] != "plan failed", text
    assert not row["outcome"].startswith("abort: separation (false)"), text
    assert row["started"], text
    assert row["start_circles"] is not None and row["start_circles"] <= START_CIRCLES, text
    assert row["outcome"] == "flown", text
    assert row["min_separation_m"] is not None and row["min_separation_m"] >= SEPARATION_SHARE * d_min_m, text
    assert row["cross_track_p95_m"] is not None and row["cross_track_p95_m"] <= BOUNDS["cross_track_p95_m"], text
    assert row["clock_error_p95_m"] is not None and row["clock_error_p95_m"] <= BOUNDS["clock_error_p95_m"], text
    assert row["arrival_error_s"] is not None and abs(row["arrival_error_s"]) <= BOUNDS["arrival_s"], text
    assert row["start_spread_s"] is not None and row["start_spread_s"] <= BOUNDS["start_spread_s"], text
