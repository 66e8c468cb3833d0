"""In-process CLI runner for the hostile-input tests: ``acoustix.cli.main.main`` with captured output
(one process start would import JAX per case)."""

from __future__ import annotations

import pytest


def fresh_log_handlers():
    """main() binds its log handler to the sys.stderr of its first call; under capsys each call has
    another one, so drop the handler and let main() bind to the current stream."""
    import logging

    log = logging.getLogger("acoustix")
    for h in list(log.handlers):
        log.removeHandler(h)


class Result:
    def __init__(self, rc, out, err):
        self.returncode, self.stdout, self.stderr = rc, out, err


@pytest.fixture
def acx(capsys, monkeypatch):
    from acoustix.cli.main import main

    def run(*args, cwd=None):
        if cwd is not None:
            monkeypatch.chdir(cwd)
        fresh_log_handlers()
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            rc = exc.code if isinstance(exc.code, int) else 2
        out, err = capsys.readouterr()
        return Result(rc, out, err)

    return run


def one_line_error(res, *needles):
    """Exit 2, exactly one stderr line starting 'acoustix: error:' (or argparse's usage + error), no traceback."""
    assert res.returncode == 2, (res.returncode, res.stdout[-2000:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error:" in ln]
    assert len(errors) == 1, lines
    for n in needles:
        assert n in errors[0], errors[0]
    return errors[0]
