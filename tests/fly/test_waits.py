"""mavplan.fly.waits on a fake clock: a line at the start and every 10 s, time-outs that name every state."""

from __future__ import annotations

import threading

import pytest

from mavplan.fly.waits import Wait, WaitAborted, WaitBoard, WaitTimeout


class FakeClock:
    """Wall seconds that move only when the board sleeps."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def _board(lines: list[str], states: str = "uav1: arming (MANUAL, disarmed); uav2: preflight ok (MANUAL, disarmed)",
           abort: threading.Event | None = None) -> tuple[WaitBoard, FakeClock]:
    clock = FakeClock()
    board = WaitBoard(lines.append, lambda: states, abort=abort, clock=clock, sleep=clock.sleep)
    return board, clock


def test_a_wait_says_when_it_starts_and_again_every_10_s_of_wall_time():
    lines: list[str] = []
    board, clock = _board(lines)
    done_at = clock.now + 35.0
    elapsed = board.wait(Wait("uav1 armed", 180.0, "wall", sees=lambda: "disarmed, refused: Arm: Gyros inconsistent",
                              option="--arm-timeout"), lambda: clock.now >= done_at, poll_s=0.5)
    assert elapsed == pytest.approx(35.0, abs=0.6)
    assert lines[0] == ("waiting for uav1 armed (up to 180 s of wall time, --arm-timeout): "
                        "disarmed, refused: Arm: Gyros inconsistent")
    progress = lines[1:]
    assert len(progress) == 3  # at 10, 20 and 30 s
    assert all(ln.startswith("still waiting for uav1 armed: ") and "of 180 s of wall time" in ln
               and ln.endswith("refused: Arm: Gyros inconsistent") for ln in progress), progress
    assert [ln.split(": ")[1].split(" of")[0] for ln in progress] == ["10", "20", "30"]


def test_a_time_out_names_the_wait_its_bound_what_it_saw_and_every_vehicles_state():
    lines: list[str] = []
    board, clock = _board(lines)
    with pytest.raises(WaitTimeout) as err:
        board.wait(Wait("uav1 armed", 30.0, "wall", sees=lambda: "disarmed in MANUAL (12 tries)", option="--arm-timeout"),
                   lambda: False, poll_s=1.0)
    text = str(err.value)
    assert text.startswith("gave up waiting for uav1 armed after 30 s of wall time, --arm-timeout: "
                           "disarmed in MANUAL (12 tries)")
    assert "uav1: arming (MANUAL, disarmed)" in text and "uav2: preflight ok (MANUAL, disarmed)" in text
    assert clock.now - 1000.0 == pytest.approx(31.0, abs=1.01)
    assert len(lines) == 1 + 3  # the start, 10, 20, 30 s


def test_a_vehicle_time_bound_runs_at_the_vehicles_speed_up():
    lines: list[str] = []
    board, clock = _board(lines)
    start = clock.now
    with pytest.raises(WaitTimeout, match="after 240 s of vehicle time, --takeoff-timeout"):
        board.wait(Wait("uav1 past its take-off", 240.0, "vehicle", option="--takeoff-timeout", rate=lambda: 5.0),
                   lambda: False, poll_s=0.5)
    assert clock.now - start == pytest.approx(48.0, abs=0.6)  # 240 vehicle s at speed-up 5
    # the lines still come every 10 s of wall time, with the elapsed vehicle seconds
    assert [ln.split(": ")[1].split(" of")[0] for ln in lines[1:]] == ["50", "100", "150", "200"]
    assert lines[0].endswith("nothing yet")  # no description given


def test_a_wait_ticked_by_its_own_loop_and_an_abort_ends_it():
    lines: list[str] = []
    abort = threading.Event()
    board, clock = _board(lines, abort=abort)
    waiting = board.open(Wait("uav2 holding", 300.0, "vehicle", sees=lambda: "r 131 m (hold 80 m)", rate=lambda: 2.0))
    for _ in range(12):
        clock.sleep(1.0)
        waiting.tick()
    assert waiting.elapsed_s == pytest.approx(24.0)
    assert lines[-1].startswith("still waiting for uav2 holding: 20 of 300 s of vehicle time; r 131 m")
    abort.set()
    with pytest.raises(WaitAborted):
        waiting.tick()


def test_a_failing_description_does_not_break_the_wait():
    lines: list[str] = []
    board, clock = _board(lines, states="")

    def broken() -> str:
        raise KeyError("seq")

    with pytest.raises(WaitTimeout) as err:
        board.wait(Wait("uav1 release", 3.0, "wall", sees=broken), lambda: False, poll_s=1.0)
    assert "(KeyError: 'seq')" in str(err.value) and "vehicles:" not in str(err.value)


@pytest.mark.parametrize(("kw", "key"), [({"clock": "gps"}, "clock"), ({"bound_s": -1.0}, "bound_s")])
def test_a_bad_wait_is_refused_naming_the_field(kw, key):
    args = {"what": "x", "bound_s": 1.0, **kw}
    with pytest.raises(ValueError, match=key):
        Wait(**args)
