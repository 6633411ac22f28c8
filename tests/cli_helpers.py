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
