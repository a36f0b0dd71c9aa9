"""The suite's progress bar: done/total, rate and ETA; redrawn in place on a terminal, plain
periodic lines otherwise."""

from __future__ import annotations

import io

from p2dx_benchmarks.progress_bar import ProgressBar, format_duration


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_format_duration() -> None:
    assert format_duration(0) == "0:00"
    assert format_duration(65.4) == "1:05"
    assert format_duration(3725) == "1:02:05"
    assert format_duration(float("nan")) == "?"
    assert format_duration(float("inf")) == "?"


def test_line_shows_done_rate_and_eta() -> None:
    clock = _Clock()
    bar = ProgressBar(10, stream=io.StringIO(), tty=False, width=10, clock=clock)
    clock.t += 20.0
    bar.update(4)  # 4 in 20 s: 0.2/s, 6 left -> 30 s
    line = bar.line()
    assert line.startswith("[####------] 4/10 missions")
    assert "0.20/s" in line
    assert "elapsed 0:20" in line
    assert line.endswith("ETA 0:30")


def test_eta_unknown_before_the_first_item_and_zero_at_the_end() -> None:
    clock = _Clock()
    bar = ProgressBar(3, stream=io.StringIO(), tty=False, clock=clock)
    assert bar.line().endswith("ETA ?")
    clock.t += 3.0
    bar.update(3)
    assert bar.line().endswith("ETA 0:00")


def test_plain_lines_are_periodic_and_the_last_is_always_written() -> None:
    clock = _Clock()
    out = io.StringIO()
    bar = ProgressBar(5, stream=out, tty=False, every_s=10.0, clock=clock)
    bar.update(0)  # first state: shown
    for done, dt in [(1, 2.0), (2, 3.0), (3, 6.0), (4, 1.0), (5, 1.0)]:
        clock.t += dt
        bar.update(done)
    bar.close()
    lines = out.getvalue().splitlines()
    # 0 at t=0; 1 and 2 are within 10 s of it; 3 at t=11 is due; 4 is not; 5 is the last
    assert [ln.split("]")[1].split()[0] for ln in lines] == ["0/5", "3/5", "5/5"]
    assert "\r" not in out.getvalue()


def test_terminal_redraws_one_line_and_close_ends_it() -> None:
    clock = _Clock()
    out = io.StringIO()
    bar = ProgressBar(2, stream=out, tty=True, redraw_s=0.0, clock=clock)
    bar.update(0)
    clock.t += 1.0
    bar.update(1)
    clock.t += 1.0
    bar.update(2)
    assert out.getvalue().count("\r") == 3
    assert "\n" not in out.getvalue()
    bar.close()
    assert out.getvalue().endswith("2/2 missions  1.00/s  elapsed 0:02  ETA 0:00\n")
