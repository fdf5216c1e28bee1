from __future__ import annotations

import pytest

from motionmanifold.control.schedule import ControlSegment, Start, check_request, parse_control, parse_start
from motionmanifold.errors import MotionManifoldError

TRIALS = ("07_04", "07_12")


def test_parse_start_forms() -> None:
    assert parse_start("07_04@0.3") == Start(trial="07_04", phase=0.3)
    assert parse_start("07_04") == Start(trial="07_04", phase=0.0)
    assert parse_start("0.5,-1,2") == Start(point=(0.5, -1.0, 2.0))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("07_04@1.0", r"\[0, 1\)"),
        ("07_04@-0.1", r"\[0, 1\)"),
        ("07_04@x", "not a number"),
        ("@0.2", "no trial"),
    ],
)
def test_parse_start_errors(text: str, message: str) -> None:
    with pytest.raises(MotionManifoldError, match=message):
        parse_start(text)


def test_parse_control_forms() -> None:
    s = parse_control("100:07_12+20")
    assert (s.start, s.trial, s.count, s.stop) == (100, "07_12", 20, 120)
    p = parse_control("5:0.1,0.2,0.3+3")
    assert p.point == (0.1, 0.2, 0.3) and p.trial is None
    # no count: held until the next segment or the end
    o = parse_control("300:07_12")
    assert (o.start, o.trial, o.count, o.spec) == (300, "07_12", None, "300:07_12")
    with pytest.raises(MotionManifoldError, match="open-ended"):
        _ = o.stop
    assert parse_control("7:0.1,0.2,0.3").point == (0.1, 0.2, 0.3)


@pytest.mark.parametrize(
    "text", ["100-07_12+20", "100:", "100:07_12+", "x:07_12+2", "0:07_12+5", "3:07_12+0", ":+", "x:07_12"]
)
def test_parse_control_errors(text: str) -> None:
    with pytest.raises(MotionManifoldError, match="--control"):
        parse_control(text)


def test_check_request_sorts_and_refuses() -> None:
    a, b = ControlSegment(50, 10, trial="07_12"), ControlSegment(10, 5, trial="07_04")
    assert check_request(Start("07_04"), [a, b], 100, TRIALS, 3) == [b, a]
    with pytest.raises(MotionManifoldError, match="no trial '07_99'"):
        check_request(Start("07_99"), [], 100, TRIALS, 3)
    with pytest.raises(MotionManifoldError, match="no trial '07_98'"):
        check_request(Start("07_04"), [ControlSegment(5, 5, trial="07_98")], 100, TRIALS, 3)
    with pytest.raises(MotionManifoldError, match="overlap"):
        check_request(Start("07_04"), [a, ControlSegment(55, 10, trial="07_04")], 100, TRIALS, 3)
    with pytest.raises(MotionManifoldError, match="past the end"):
        check_request(Start("07_04"), [ControlSegment(95, 10, trial="07_04")], 100, TRIALS, 3)
    with pytest.raises(MotionManifoldError, match="needs 3 values"):
        check_request(Start(point=(1.0, 2.0)), [], 100, TRIALS, 3)
    # touching segments do not overlap
    check_request(
        Start("07_04"),
        [ControlSegment(10, 5, trial="07_04"), ControlSegment(15, 5, trial="07_12")],
        20,
        TRIALS,
        3,
    )


def test_open_ended_segments_hold_until_the_next_or_the_end() -> None:
    a, b, c = parse_control("10:07_12"), parse_control("40:07_04+5"), parse_control("60:07_12")
    got = check_request(Start("07_04"), [c, a, b], 100, TRIALS, 3)
    assert [(s.start, s.count) for s in got] == [(10, 30), (40, 5), (60, 40)]
    # an open segment ends where the next starts: two at one frame overlap
    with pytest.raises(MotionManifoldError, match="overlap"):
        check_request(
            Start("07_04"), [parse_control("10:07_12"), parse_control("10:07_04+3")], 100, TRIALS, 3
        )
    with pytest.raises(MotionManifoldError, match="starts past the end"):
        check_request(Start("07_04"), [parse_control("100:07_12")], 100, TRIALS, 3)
