"""Tests of exojax.progress: a bar on a terminal, plain lines every few percent elsewhere."""

import io

from exojax.runs.progress import Progress


def test_a_log_gets_a_plain_line_every_five_percent_and_at_the_end():
    """Off a terminal, 100 steps give 20 lines, each with the count and the status, no \\r."""
    stream = io.StringIO()
    with Progress(100, "tune", stream=stream, every=0.05) as progress:
        for k in range(1, 101):
            progress.update(k, best=1.0 / k)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 20
    assert "\r" not in stream.getvalue()
    assert lines[0].startswith("tune: 5/100 (5 %)  best 0.2")
    assert "left" in lines[0] and "left" not in lines[-1]
    assert lines[-1].startswith("tune: 100/100 (100 %)")


def test_a_resumed_run_reports_from_where_it_starts():
    """A run resumed at step 60 of 100 reports 60..100 only, the first line at 60."""
    stream = io.StringIO()
    progress = Progress(100, "tune", stream=stream, every=0.1)
    for k in range(60, 101):
        progress.update(k)
    lines = stream.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == [
        "60/100",
        "70/100",
        "80/100",
        "90/100",
        "100/100",
    ]


def test_a_few_steps_report_each_step():
    """With fewer steps than lines asked for, every step gets its line."""
    stream = io.StringIO()
    progress = Progress(3, "Z-N", stream=stream)
    for k in (1, 2, 3):
        progress.update(k, joint="hip")
    assert len(stream.getvalue().splitlines()) == 3


def test_a_terminal_gets_a_tqdm_bar():
    """Interactive, the bar is tqdm's: the description, the count and the status in one line."""
    stream = io.StringIO()
    with Progress(10, "tune", stream=stream, interactive=True) as progress:
        for k in range(1, 11):
            progress.update(k, best=0.5)
    text = stream.getvalue()
    assert "\r" in text and "tune" in text and "10/10" in text and "best 0.5" in text
