"""Progress displays: a tqdm bar on a terminal, a few plain lines in a log (issue 16)."""

from __future__ import annotations

import io

import pytest

import efb_pin._progress as progress
from efb_pin._progress import LogProgress, progress_bar


class Clock:
    """A clock the test moves by hand (no sleeping)."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress, "_now", c)
    return c


def lines_of(stream: io.StringIO) -> list[str]:
    text = stream.getvalue()
    assert "\r" not in text  # no carriage returns: every update is its own line, or none
    assert text.endswith("\n")
    return text.splitlines()


def test_a_log_gets_a_few_lines_of_a_long_loop(clock):
    out = io.StringIO()
    bar = progress_bar(range(1000), desc="train mlp [theta]", unit="epoch", file=out)
    assert isinstance(bar, LogProgress)  # a StringIO is no terminal
    for i in bar:
        clock.t += 1.0  # one epoch a second: 1000 s in all
        bar.set_postfix(train=f"{1 / (i + 1):.3g}", best=i)
    lines = lines_of(out)
    assert 3 <= len(lines) <= 15
    assert lines[0] == "train mlp [theta]: 0/1000 epoch (0 %)"
    assert lines[1].startswith("train mlp [theta]: 100/1000 epoch (10 %), 1 min 40 s elapsed, "
                               "~15 min 0 s left, train=")
    assert lines[-1].startswith("train mlp [theta]: 1000/1000 epoch (100 %), 16 min 40 s elapsed")
    assert lines[-1].endswith("best=999")
    assert "left" not in lines[-1]


def test_a_fast_loop_prints_its_start_and_its_end(clock):
    out = io.StringIO()
    for _ in progress_bar(range(1000), desc="fast", file=out):
        pass  # the clock stands still: no line is due before the end
    assert lines_of(out) == ["fast: 0/1000 it (0 %)", "fast: 1000/1000 it (100 %), 0 s elapsed"]


def test_lines_come_at_most_every_min_interval(clock):
    out = io.StringIO()
    bar = progress_bar(total=100, desc="x", file=out)
    for _ in range(100):
        clock.t += 0.5  # 10 % every 5 s: steps come faster than MIN_INTERVAL allows
        bar.update()
    bar.close()
    lines = lines_of(out)
    assert len(lines) == 6  # start, every other step (10 s apart), end
    assert [line.split(":")[1].split()[0] for line in lines] == [
        "0/100", "20/100", "40/100", "60/100", "80/100", "100/100"]


def test_a_slow_step_still_prints_after_max_silence(clock):
    out = io.StringIO()
    bar = progress_bar(total=100, desc="slow", unit="epoch", file=out)
    clock.t += progress.MAX_SILENCE + 1
    bar.update()  # 1 %: no new step, but minutes without a line
    clock.t += 20
    bar.update()  # 2 %: soon after, no line
    assert len(lines_of(out)) == 2
    assert "1/100 epoch (1 %), 5 min 1 s elapsed, ~8 h 16 min left" in lines_of(out)[1]
    bar.close()
    assert lines_of(out)[-1] == "slow: 2/100 epoch (2 %), 5 min 21 s elapsed"


def test_disable_prints_nothing_and_still_iterates(clock):
    out = io.StringIO()
    bar = progress_bar(range(50), desc="quiet", file=out, disable=True)
    seen = []
    for i in bar:
        clock.t += 100
        bar.set_postfix(i=i)
        seen.append(i)
    bar.close()
    assert seen == list(range(50)) and out.getvalue() == ""


def test_log_false_is_quiet_off_a_terminal_only(clock):
    out = io.StringIO()
    bar = progress_bar(total=10, desc="nested", file=out, log=False, position=1, leave=False)
    bar.reset(total=5)
    bar.update(5)
    bar.set_description("other")
    bar.close()
    assert out.getvalue() == ""


def test_the_interface_the_study_uses(clock):
    out = io.StringIO()
    with progress_bar(total=50, desc="study s", unit="s", file=out, position=0,
                      bar_format="{l_bar}{bar}") as bar:  # tqdm-only options are ignored
        clock.t += 30
        bar.update(40)  # estimates: the tasks take longer than the total says
        bar.set_postfix_str("train mlp")
        bar.update(30)
        assert (bar.n, bar.total) == (70, 50)
    lines = lines_of(out)
    assert lines[-1] == "study s: 70 s, 30 s elapsed, train mlp"  # past the total: no %
    bar.close()  # closing twice prints nothing more
    assert len(lines_of(out)) == len(lines)


def test_refresh_prints_now_but_never_twice_the_same(clock):
    out = io.StringIO()
    bar = progress_bar(total=10, desc="r", file=out)
    bar.update(3)
    bar.refresh()
    bar.refresh()
    assert lines_of(out) == ["r: 0/10 it (0 %)", "r: 3/10 it (30 %), 0 s elapsed, ~0 s left"]


def test_a_broken_stream_does_not_stop_the_work(clock):
    out = io.StringIO()
    bar = progress_bar(range(3), desc="b", file=out)
    out.close()  # e.g. stderr closed under the process
    assert list(bar) == [0, 1, 2]


def test_a_terminal_gets_tqdm(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    from tqdm.auto import tqdm

    out = Tty()
    bar = progress_bar(range(3), desc="tty", unit="epoch", file=out)
    assert isinstance(bar, tqdm)
    assert list(bar) == [0, 1, 2]
    assert "\r" in out.getvalue() and "3/3" in out.getvalue()


def test_durations_read_as_minutes_and_hours():
    assert progress._duration(0.4) == "0 s"
    assert progress._duration(62) == "1 min 2 s"
    assert progress._duration(2 * 3600 + 5 * 60 + 7) == "2 h 5 min"
