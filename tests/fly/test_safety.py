"""The separation watch (mavplan.fly.safety): prediction along each vehicle's own path, graded response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.fly.safety import (
    Alarm,
    SeparationWarning,
    SeparationWatch,
    avoidance_step,
    estimate_motion,
    predict_ctrv,
    separation_alarm,
)

RATE_HZ = 10.0


def _circle(centre, radius, speed, clockwise, theta0):
    """A path on a circle: t -> (position, velocity) ENU, starting at angle theta0 (rad from east)."""
    w = (-1.0 if clockwise else 1.0) * speed / radius

    def at(t):
        th = theta0 + w * t
        p = np.array([centre[0] + radius * math.cos(th), centre[1] + radius * math.sin(th), 120.0])
        v = np.array([-radius * w * math.sin(th), radius * w * math.cos(th), 0.0])
        return p, v

    return at


def _line(p0, vel):
    p0, vel = np.asarray(p0, dtype=float), np.asarray(vel, dtype=float)
    return lambda t: (p0 + vel * t, vel.copy())


def _reports(path, t_now, rng, window_s=3.0, noise_m_s=0.3):
    """The last ``window_s`` of 10-Hz reports of ``path`` up to ``t_now``, velocity noise ``noise_m_s`` (1 sigma)."""
    ts = np.arange(t_now - window_s, t_now + 1e-9, 1.0 / RATE_HZ)
    ps, vs = zip(*(path(t) for t in ts))
    v = np.array(vs) + rng.normal(0.0, noise_m_s, (len(ts), 3)) * np.array([1.0, 1.0, 0.2])
    return ts, np.array(ps), v


def _fly_pair(path_a, path_b, t_end, watch, states=("holding", "to hold"), t_start=3.0):
    """Feed ``watch`` every 0.2 s of vehicle time; returns [(t, result)] of every non-None result and the true min distance."""
    rng = np.random.default_rng(7)
    out = []
    true_min = math.inf
    for t in np.arange(t_start, t_end, 0.2):
        ta, pa, va = _reports(path_a, t, rng)
        tb, pb, vb = _reports(path_b, t, rng)
        true_min = min(true_min, float(np.linalg.norm(pa[-1] - pb[-1])))
        r = watch.assess("uav1", estimate_motion(ta, pa, va), 0.0, states[0],
                         "uav2", estimate_motion(tb, pb, vb), 0.0, states[1], float(t))
        if r is not None:
            out.append((float(t), r))
            if isinstance(r, Alarm):
                break
    return out, true_min


def test_the_turn_rate_of_a_hold_circle_is_recovered_and_predicted_on_the_circle():
    path = _circle((0.0, 0.0), 100.0, 20.0, clockwise=True, theta0=0.3)
    t, p, v = _reports(path, 10.0, np.random.default_rng(1))
    m = estimate_motion(t, p, v)
    assert m.turn_rate == pytest.approx(-0.2, rel=0.05)  # clockwise: v / r = 0.2 rad/s, turning right
    ahead = predict_ctrv(m, [2.0, 5.0, 8.0])
    radii = np.hypot(ahead[:, 0], ahead[:, 1])
    assert np.all(np.abs(radii - 100.0) < 8.0), radii  # stays on the circle, where a straight line leaves it


def test_two_turning_aircraft_a_straight_line_says_would_meet_but_stay_63_m_apart_do_not_alarm():
    """Flight 3 of issue 16: the straight-line alarm ("would be 38 m apart in 5.0 s") on tracks never below 63 m.

    Two 100-m holds, 263 m centre to centre (the rings 63 m apart), flown mirror-wise at 20 m/s: before
    the gap their tangents converge, so a straight line predicts them meeting.
    """
    a = _circle((0.0, 0.0), 100.0, 20.0, clockwise=True, theta0=math.radians(80))
    b = _circle((263.0, 0.0), 100.0, 20.0, clockwise=False, theta0=math.radians(100))
    d_min = 40.0
    straight = []
    for t in np.arange(3.0, 80.0, 0.2):
        (pa, va), (pb, vb) = a(t), b(t)
        if separation_alarm("uav1", pa, va, "uav2", pb, vb, d_min, 5.0) is not None:
            straight.append(t)
    assert straight, "the straight-line check must see a conflict here (else the test shows nothing)"
    watch = SeparationWatch(d_min=d_min, abort_m=d_min / 2)
    results, true_min = _fly_pair(a, b, 80.0, watch, states=("holding", "holding"))
    assert true_min >= 62.9
    assert results == []  # no warning, no abort


def test_turning_apart_mid_schedule_does_not_alarm():
    """Flight 4: mid-schedule, 243 m apart, a straight line on two turning UAVs said 39 m in 5 s."""
    a = _circle((0.0, 0.0), 150.0, 22.0, clockwise=False, theta0=math.radians(-90))  # heads east, turning north
    b = _circle((350.0, -20.0), 150.0, 22.0, clockwise=True, theta0=math.radians(-90))  # heads west, turning north
    straight = [t for t in np.arange(3.0, 12.0, 0.2)
                if separation_alarm("uav1", *a(t), "uav2", *b(t), 40.0, 5.0) is not None]
    assert straight, "the straight-line check must see a conflict here"
    watch = SeparationWatch(d_min=40.0, abort_m=20.0)
    results, true_min = _fly_pair(a, b, 12.0, watch, states=("timed", "timed"))
    assert results == [], results
    assert true_min > 40.0


def test_a_head_on_converge_warns_first_then_aborts_below_the_hard_minimum():
    a = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])
    b = _line([900.0, 5.0, 120.0], [-20.0, 0.0, 0.0])
    watch = SeparationWatch(d_min=40.0, abort_m=20.0)
    results, _ = _fly_pair(a, b, 30.0, watch, states=("lead-in", "lead-in"))
    kinds = [type(r) for _, r in results]
    assert kinds[0] is SeparationWarning and kinds[-1] is Alarm, results
    assert kinds.count(SeparationWarning) == 1  # said once per episode
    (t_warn, w), (t_abort, alarm) = results[0], results[-1]
    assert t_abort - t_warn >= 3.0  # warned well before
    gap_at_abort = 900.0 - 40.0 * t_abort
    assert 20.0 < gap_at_abort < 200.0  # aborted on the short-horizon prediction, not at d_min
    assert "hard minimum 20 m" in alarm.reason and "--abort-separation" in alarm.reason
    assert "below d_min 40 m" in w.text


def test_a_predicted_approach_below_the_hard_minimum_must_stand_for_confirm_s_to_abort():
    """ArduPlane SITL in 6 m/s wind: one cycle's turn-rate fit predicted 19.9 m in 3 s for a pair 139 m apart that
    then passed 36.5 m apart, and the fleet was aborted.  A predicted approach aborts once it has stood for
    confirm_s (1 s of vehicle time); one that lapses is forgotten."""
    a = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])
    b = _line([105.0, 5.0, 120.0], [-20.0, 0.0, 0.0])  # at t = 0: 105 m apart, closing at 40 m/s
    far = _line([2000.0, 5.0, 120.0], [20.0, 0.0, 0.0])
    rng = np.random.default_rng(3)

    def motion(path):
        return estimate_motion(*_reports(path, 0.0, rng))

    watch = SeparationWatch(d_min=40.0, abort_m=20.0)
    ma, closing, clear = motion(a), motion(b), motion(far)
    assert not isinstance(watch.assess("uav1", ma, 0.0, "timed", "uav2", closing, 0.0, "timed", 10.0), Alarm)
    assert not isinstance(watch.assess("uav1", ma, 0.0, "timed", "uav2", closing, 0.0, "timed", 10.6), Alarm)
    alarm = watch.assess("uav1", ma, 0.0, "timed", "uav2", closing, 0.0, "timed", 11.0)
    assert isinstance(alarm, Alarm) and "predicted for 1.0 s" in alarm.reason, alarm
    lapsing = SeparationWatch(d_min=40.0, abort_m=20.0)
    assert not isinstance(lapsing.assess("uav1", ma, 0.0, "timed", "uav2", closing, 0.0, "timed", 20.0), Alarm)
    assert not isinstance(lapsing.assess("uav1", ma, 0.0, "timed", "uav2", clear, 0.0, "timed", 20.4), Alarm)
    assert not isinstance(lapsing.assess("uav1", ma, 0.0, "timed", "uav2", closing, 0.0, "timed", 21.2), Alarm)


def test_d_min_alone_warns_and_never_aborts():
    """Two UAVs flying side by side 30 m apart: below d_min 40, above the hard minimum 20."""
    a = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])
    b = _line([0.0, 30.0, 120.0], [20.0, 0.0, 0.0])
    watch = SeparationWatch(d_min=40.0, abort_m=20.0)
    results, _ = _fly_pair(a, b, 60.0, watch, states=("holding", "to hold"))
    assert len(results) == 1 and isinstance(results[0][1], SeparationWarning), results
    w = results[0][1]
    assert (w.step, w.target) == ("LOITER_HERE", "uav2")
    assert watch.loitering() == {"uav2"}


def test_a_warning_ends_after_the_pair_has_been_clear_for_clear_s():
    watch = SeparationWatch(d_min=40.0, abort_m=20.0, clear_s=3.0)
    rng = np.random.default_rng(5)
    near = _line([0.0, 30.0, 120.0], [20.0, 0.0, 0.0])
    far = _line([0.0, 300.0, 120.0], [20.0, 0.0, 0.0])
    own = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])

    def feed(other, t):
        ta, pa, va = _reports(own, t, rng)
        tb, pb, vb = _reports(other, t, rng)
        return watch.assess("uav1", estimate_motion(ta, pa, va), 0.0, "holding", "uav2",
                            estimate_motion(tb, pb, vb), 0.0, "holding", t)

    assert isinstance(feed(near, 5.0), SeparationWarning)
    assert watch.steps() == {"HOLD_LONGER"}
    assert feed(far, 6.0) is None and watch.steps() == {"HOLD_LONGER"}  # not yet clear for 3 s
    assert feed(far, 9.5) is None and watch.steps() == set()


@pytest.mark.parametrize(("states", "expected"), [
    (("to hold", "holding"), ("LOITER_HERE", "uav1")),
    (("holding", "takeoff"), ("LOITER_HERE", "uav2")),
    (("holding", "waiting release"), ("HOLD_LONGER", None)),
    (("timed", "timed"), ("KEEP_PLAN", None)),
    (("lead-in", "timed"), ("KEEP_PLAN", None)),
])
def test_the_avoidance_step_follows_the_states(states, expected):
    assert avoidance_step("uav1", states[0], "uav2", states[1]) == expected


@pytest.mark.parametrize("abort_m", [0.0, -1.0, 41.0, math.nan])
def test_a_hard_minimum_outside_0_to_d_min_is_refused(abort_m):
    with pytest.raises(ValueError, match="abort separation"):
        SeparationWatch(d_min=40.0, abort_m=abort_m)



# --------------------------------------------------------------------------- the flight's watch, on stub vehicles


class _StubVehicle:
    """What Flight._safety reads of a Vehicle: its reports (Sample), state, clock rate, plan and link."""

    def __init__(self, name, plan, path, t_now, state):
        import time

        from mavplan.fly.vehicle import Sample

        self.name, self.plan, self.state = name, plan, state
        self.clock = type("Clock", (), {"rate": 1.0})()
        wall_now = time.monotonic()
        ts = np.arange(t_now - 3.0, t_now + 1e-9, 0.1)
        self.samples = []
        for t in ts:
            p, v = path(t)
            self.samples.append(Sample(float(t), wall_now - (t_now - t), p, v, 20.0, 5, None))
        self.logged: list[str] = []
        # what the link watch reads: an armed vehicle in AUTO, heard just now (no outage)
        self.telemetry = type("Telemetry", (), {"armed": True, "mode": "AUTO", "seq": 0, "boot_s": float(t_now),
                                                "last_position_wall": wall_now})()

    def silent_for_s(self):
        return 0.0

    def clock_measured(self):
        return True

    def coast(self, rate, now=None):
        assert rate is None  # heard just now: its clock is the fit's

    def log(self, kind, text):
        self.logged.append(text)


def _flight_with(fleet, tmp_path, paths, states, t_now, **options):
    from mavplan.fly.flight import Flight, FlyOptions

    flight = Flight(fleet, FlyOptions(out_dir=tmp_path, **options))
    flight.vehicles = [_StubVehicle(u.name, u, path, t_now, st) for u, path, st in zip(fleet.uavs, paths, states)]
    return flight


def test_the_flights_watch_flies_on_with_two_turning_uavs_a_straight_line_would_abort(fleet, tmp_path):
    d_min = fleet.d_min  # plane_sitl: 60 m; rings 63 m apart scaled to it: 1.6 d_min
    a = _circle((0.0, 0.0), 100.0, 20.0, clockwise=True, theta0=math.radians(80))
    b = _circle((200.0 + 1.6 * d_min, 0.0), 100.0, 20.0, clockwise=False, theta0=math.radians(100))
    for t_now in np.arange(3.0, 40.0, 0.5):
        flight = _flight_with(fleet, tmp_path, (a, b), ("holding", "holding"), float(t_now))
        flight._safety()
        assert not flight.abort.is_set(), (t_now, flight.alarm)
        assert flight.watch.active == {}


def test_the_flights_watch_aborts_a_head_on_below_the_hard_minimum_and_names_it(fleet, tmp_path):
    a = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])
    b = _line([2000.0, 5.0, 120.0], [-20.0, 0.0, 0.0])
    said = []
    watch = None  # one watch for the whole flight (a predicted approach must stand for its confirm_s)
    for t_now in np.arange(3.0, 60.0, 0.2):
        flight = _flight_with(fleet, tmp_path, (a, b), ("timed", "timed"), float(t_now), abort_separation_m=25.0)
        watch = flight.watch = watch or flight.watch
        flight.say = said.append  # type: ignore[method-assign]
        flight._safety()
        if flight.abort.is_set():
            break
    assert flight.abort.is_set()
    gap = 2000.0 - 40.0 * t_now
    assert 25.0 < gap < 160.0, gap  # aborted on the 3-s prediction, before the hard minimum is reached
    assert "below the hard minimum 25 m (--abort-separation; d_min 60 m)" in flight.alarm.reason


def test_a_climbing_uav_in_a_warning_is_told_to_loiter_and_resumes_auto_when_clear(fleet, tmp_path):
    import threading

    a = _line([0.0, 0.0, 120.0], [20.0, 0.0, 0.0])
    b = _line([0.0, 45.0, 120.0], [20.0, 0.0, 0.0])  # 45 m abreast: below d_min 60, above the hard minimum 30
    flight = _flight_with(fleet, tmp_path, (a, b), ("holding", "to hold"), 10.0)
    modes: list[tuple[str, str]] = []
    done = threading.Event()

    def mode(v, m, attempts=5):
        modes.append((v.name, m))
        if m == "AUTO":
            done.set()

    flight._mode = mode  # type: ignore[method-assign]
    flight._safety()
    assert not flight.abort.is_set()
    (w,) = flight.watch.active.values()
    assert (w.step, w.target) == ("LOITER_HERE", "uav2")
    assert any("SEPARATION WARNING" in t for t in flight.vehicles[1].logged)
    flight.watch.active.clear()  # the warning clears
    assert done.wait(5.0)
    assert modes == [("uav2", "LOITER"), ("uav2", "AUTO")]
