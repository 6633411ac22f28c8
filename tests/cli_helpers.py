"""Assertions shared by the CLI error tests: bad input is one clear line on stderr, never a traceback."""

from __future__ import annotations


def one_error_line(capsys, *needles: str) -> str:
    """The captured stderr, asserted to be one line without a traceback that contains every ``needle``."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


def sigint_at_default() -> None:
    """``preexec_fn`` of a subprocess that a test stops with Ctrl-C: SIGINT back at its default disposition.

    A shell starts a background job (``cmd &``) with SIGINT ignored, and a child inherits that: a
    test suite launched that way would send its Ctrl-C to processes that cannot receive it. Python
    turns a default SIGINT into KeyboardInterrupt, which is what these tests are about."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
