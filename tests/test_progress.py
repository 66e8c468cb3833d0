"""Stage feedback (acoustix.progress): quick stages are silent, slow ones say what they do."""

import io
import time

from acoustix.progress import stage


def test_quick_stage_is_silent_and_slow_stage_says_what_it_does(monkeypatch):
    monkeypatch.delenv("ACOUSTIX_PROGRESS", raising=False)
    out, rec = io.StringIO(), {}
    with stage("quick", record=rec, after_s=5.0, stream=out):
        pass
    assert out.getvalue() == "" and rec["quick"] >= 0
    with stage("tracing 2048 rays", record=rec, key="trace_s", after_s=0.05, stream=out):
        time.sleep(0.3)
    lines = out.getvalue().splitlines()
    assert lines[0] == "acoustix: tracing 2048 rays ..."
    assert lines[1].startswith("acoustix: tracing 2048 rays: ") and lines[1].endswith(" s")
    assert rec["trace_s"] >= 0.3


def test_progress_variable_silences_or_shows_everything(monkeypatch):
    out = io.StringIO()
    monkeypatch.setenv("ACOUSTIX_PROGRESS", "0")
    with stage("slow", after_s=0.0, stream=out):
        time.sleep(0.1)
    assert out.getvalue() == ""
    monkeypatch.setenv("ACOUSTIX_PROGRESS", "1")
    with stage("quick", after_s=10.0, stream=out):
        pass
    assert out.getvalue().startswith("acoustix: quick ...\nacoustix: quick: ")


def test_stage_records_time_even_when_the_body_fails():
    rec = {}
    try:
        with stage("failing", record=rec, stream=io.StringIO()):
            raise ValueError("boom")
    except ValueError:
        pass
    assert "failing" in rec
