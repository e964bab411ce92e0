"""The console entry point: usage mistakes are one line and exit 2."""

from __future__ import annotations

import pytest

from frfid_cli.app import main


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["measure", "--robot", "slave", "--duration", "abc"], "--duration"),
        (["measure", "--robt", "slave"], "No such option: --robt"),
        (["nosuch"], "No such command 'nosuch'"),
    ],
)
def test_usage_errors_are_one_line(capsys, argv, fragment) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("frfid: error: ")
    assert fragment in err
    assert "\n" not in err


def test_help_exits_zero(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in ("measure", "fit", "tune", "simulate", "pipeline", "show"):
        assert command in out
