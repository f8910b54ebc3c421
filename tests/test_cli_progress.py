"""The command line's progress: a bar on a terminal, log lines elsewhere, a line while a
long stage is silent, nothing when quiet."""

import io
import time

from jaxslip.cli.runner import Reporter


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_loop_logs_counts_elapsed_and_time_left_off_a_terminal(monkeypatch):
    out = io.StringIO()
    r = Reporter(stream=out)
    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    for _ in r.progress(range(4), "fitting"):
        clock[0] += 3.0  # each item takes 3 s
    # a line at most every 5 s, and one at the end
    assert out.getvalue().splitlines() == [
        "jaxslip:   fitting: 2/4 done, 6.0 s, about 6 s left",
        "jaxslip:   fitting: 4/4 done, 12.0 s",
    ]


def test_verbose_logs_every_item_and_quiet_nothing():
    out = io.StringIO()
    assert list(Reporter(stream=out, verbose=True).progress("abc", "seeds")) == list("abc")
    counts = [line.split("seeds: ", 1)[1].split(" ")[0] for line in out.getvalue().splitlines()]
    assert counts == ["1/3", "2/3", "3/3"]
    quiet = io.StringIO()
    assert list(Reporter(stream=quiet, quiet=True).progress("abc", "seeds")) == list("abc")
    with Reporter(stream=quiet, quiet=True).stage("x", "working"):
        pass
    assert quiet.getvalue() == ""


def test_a_terminal_gets_a_bar_not_lines():
    term = _Terminal()
    r = Reporter(stream=term)
    assert list(r.progress(range(3), "rides")) == [0, 1, 2]
    assert "rides" in term.getvalue() and "done," not in term.getvalue()


def test_a_silent_stage_says_it_is_still_running():
    out = io.StringIO()
    r = Reporter(stream=out)
    r.heartbeat = 0.2  # s
    with r.stage("fit", "fitting through the ODE"):
        time.sleep(0.7)
    text = out.getvalue()
    assert text.startswith("jaxslip: fitting through the ODE ...\n")
    assert "jaxslip:   fit: still running, 0 s" in text
    assert text.rstrip().endswith("s") and "fit done in" in text
    n = text.count("still running")
    time.sleep(0.4)
    assert out.getvalue().count("still running") == n  # the heartbeat ends with the stage
