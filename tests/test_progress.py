"""Progress reports fit their stream (issue 32): a tqdm bar on a terminal, a few plain lines on a pipe or file."""
import io

import pytest

from crashseat_env.common.progress import PlainProgress, progress_bar


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_plain_lines_are_bounded_by_the_interval_and_end_with_the_total():
    buf, clock = io.StringIO(), FakeClock()
    bar = progress_bar(range(1000), "stage", stream=buf, clock=clock)
    assert isinstance(bar, PlainProgress)
    seen = 0
    for _ in bar:
        clock.t += 0.02                            # 1000 items over 20 s: at most one line per 5 s, and the last
        seen += 1
    lines = buf.getvalue().splitlines()
    assert seen == 1000
    assert 1 <= len(lines) <= 20 / 5 + 1, lines
    assert lines[-1].startswith("stage: 1000/1000") and "\r" not in buf.getvalue()
    assert all(line.startswith("stage: ") for line in lines)


def test_plain_updates_and_a_short_stage_give_one_final_line():
    buf, clock = io.StringIO(), FakeClock()
    bar = progress_bar(desc="validate", total=9, stream=buf, clock=clock)
    for _ in range(9):
        bar.update()
    bar.close()
    bar.close()                                    # closing twice writes nothing more
    assert buf.getvalue().splitlines() == ["validate: 9/9 (0 s)"]


def test_plain_counts_without_a_total_and_from_an_initial_count():
    buf, clock = io.StringIO(), FakeClock()
    with progress_bar(desc="training", initial=100, unit="step", stream=buf, clock=clock) as bar:
        for _ in range(3):
            clock.t += 6.0
            bar.update(50)
        assert bar.n == 250
    assert buf.getvalue().splitlines() == ["training: 150 step (6 s)", "training: 200 step (12 s)",
                                           "training: 250 step (18 s)"]


def test_disabled_progress_writes_nothing():
    buf = io.StringIO()
    assert list(progress_bar(range(5), "quiet", stream=buf, disable=True)) == list(range(5))
    assert buf.getvalue() == ""
    assert progress_bar(range(5), "quiet", stream=Terminal(), disable=True).__class__ is PlainProgress


def test_a_terminal_gets_a_tqdm_bar():
    from tqdm import tqdm

    term = Terminal()
    bar = progress_bar(range(3), "bar", stream=term)
    assert isinstance(bar, tqdm)
    assert list(bar) == [0, 1, 2]
    assert "bar: 100%" in term.getvalue()


def test_soak_progress_on_a_pipe_is_plain(capsys):
    from crashseat_env.bench.soak import soak

    r = soak(episodes=8, num_envs=4)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert r["episodes"] >= 8
    assert "\r" not in err and 1 <= len(lines) <= 3, lines       # a second-long run: its final line, maybe one more
    assert lines[-1].startswith(f"soak episodes: {r['episodes']}/8 episode")


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_the_oracle_reports_plain_lines_off_a_terminal(monkeypatch):
    import sys

    from crashseat_env.baselines import get_policy
    from crashseat_env.baselines.oracle import solve_batch
    from crashseat_env.physics.params import make_params

    assert get_policy("oracle").progress is True            # the stream decides the form, not the caller
    stream = io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    solve_batch(make_params(occupant="50M", pulse="paper", absorber="mrea"), progress=True)
    err = stream.getvalue()
    lines = err.splitlines()
    assert "\r" not in err and 1 <= len(lines) <= 4, lines    # a few seconds' solve: its final line, maybe more
    assert lines[-1].startswith("oracle: 1 scenario: ") and " round (" in lines[-1] and "active=0" in lines[-1]
