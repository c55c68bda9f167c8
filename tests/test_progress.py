"""The progress bars' arithmetic and their lines on stderr (:mod:`apaa_jax.progress`), by hand."""

from __future__ import annotations

import time

import pytest

from apaa_jax.progress import Bar, steady_rate, ticker, train_fields


def test_steady_rate_by_hand():
    assert steady_rate(10, 5.0) == 2.0
    # 3 of the 5 s were compiling: 10 units in 2 s of work.
    assert steady_rate(10, 5.0, 3.0) == 5.0
    assert steady_rate(0, 5.0) is None  # nothing done yet
    assert steady_rate(10, 3.0, 3.0) is None  # no second of work yet
    assert steady_rate(10, 2.0, 3.0) is None  # a clock that moved back: no rate, not < 0
    assert steady_rate(1, 0.5) == 2.0


def test_train_fields_are_formatted_by_hand():
    assert train_fields(12.345, 19.6, 0.12345) == {"TCR": "12.3", "epsilon": "0.123",
                                                   "ep/s": "20"}
    assert train_fields(-1.25, 0.4) == {"TCR": "-1.2", "ep/s": "0"}


def test_a_bar_shows_its_fields_and_prints_its_final_line_once(capsys):
    now = [0.0]
    bar = Bar(10, unit="ep", desc="train", clock=lambda: now[0])
    now[0] = 2.0
    bar.advance(4, {"TCR": "1.0"})
    now[0] = 4.0
    bar.advance(6, {"TCR": "2.5"})
    bar.close()
    err = capsys.readouterr().err
    lines = [x for x in err.replace("\r", "\n").split("\n") if x.strip()]
    assert lines[-1].startswith("train: 100%") and "10/10 ep" in lines[-1]
    assert "TCR=2.5" in lines[-1]
    # The final state is on screen once: the bar's close does not print it again.
    assert sum("10/10" in x for x in lines) == 1, lines
    assert bar.remaining_s() == 0.0


def test_a_disabled_bar_prints_nothing_and_still_counts(capsys):
    bar = Bar(5, enabled=False)
    bar.advance(2)
    bar.exclude(1.0)
    assert bar.excluded == 1.0
    bar.close()
    assert capsys.readouterr().err == ""


def test_ticker_shows_the_elapsed_time_once_at_the_end(capsys):
    with ticker("beam search W=4 (task)", every=0.01):
        time.sleep(0.05)
    err = capsys.readouterr().err
    lines = [x for x in err.replace("\r", "\n").split("\n") if x.strip()]
    assert lines and all(x.startswith("beam search W=4 (task): 00:0") for x in lines)
    assert err.count("\n") == 1  # one final line
    with ticker("quiet", enabled=False):
        pass
    assert capsys.readouterr().err == ""
    # A failing body still ends its line (and the thread): the error is the body's.
    with pytest.raises(RuntimeError, match="boom"):
        with ticker("failing", every=0.01):
            raise RuntimeError("boom")
    assert capsys.readouterr().err.count("\n") == 1


def _lines(err: str) -> list[str]:
    return [x for x in err.replace("\r", "\n").split("\n") if x.strip()]


def test_every_line_the_bar_draws_by_hand(capsys):
    """With a clock that moves 2 s per update, the bar draws its start and each update once,
    each with the fields of that update (none drawn early with the old count), then nothing
    more on close."""
    now = [0.0]
    bar = Bar(10, desc="train", clock=lambda: now[0])
    now[0] = 2.0
    bar.advance(4, {"TCR": "1.0"})
    now[0] = 4.0
    bar.advance(6, {"TCR": "2.5"})
    bar.close()
    assert _lines(capsys.readouterr().err) == [
        "train:   0%|          | 0/10 ep [00:00<?]",
        "train:  40%|████      | 4/10 ep [00:02<00:03, TCR=1.0]",
        "train: 100%|██████████| 10/10 ep [00:04<00:00, TCR=2.5]"]


def test_a_bar_on_the_real_clock_with_its_defaults(capsys):
    bar = Bar(2)
    bar.advance(2)
    bar.exclude(1.0)
    bar.exclude(2.0)  # the excluded seconds add up
    assert bar.excluded == 3.0
    bar.close()
    last = _lines(capsys.readouterr().err)[-1]
    assert last.startswith("100%|") and " 2/2 ep [" in last and last.endswith("]")
