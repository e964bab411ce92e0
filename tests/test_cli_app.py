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


@pytest.mark.parametrize(
    ("argv", "usage", "missing"),
    [
        ([], "Usage: frfid [OPTIONS] COMMAND", "Missing command"),
        (["show"], "Usage: frfid show [OPTIONS]", "Missing argument"),
        (["measure"], "Usage: frfid measure [OPTIONS]", "expected --robot NAME or --from FILE"),
    ],
)
def test_no_arguments_print_help_once_and_exit_2(capsys, argv, usage, missing) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert text.count("Usage:") == 1
    assert usage in text
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith("frfid: error: ") and missing in last


def test_version(capsys) -> None:
    from frfid import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"frfid {__version__}"


@pytest.mark.parametrize("command", ["measure", "show", "fit", "tune", "simulate", "pipeline"])
def test_boolean_flags_render_as_flags(capsys, command) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "<bool>" not in out
    flags = [line.split() for line in out.splitlines() if line.strip().startswith("--json")]
    assert flags, f"frfid {command} --help lists no --json flag"
    # a flag takes no value: the next word on its help line is the help text
    assert all(not words[1].startswith("<") for words in flags)


def test_cli_uses_public_typer_api_only() -> None:
    import ast
    from pathlib import Path

    cli = Path(__file__).resolve().parents[1] / "cli"
    for source in cli.glob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in (n for n in names if n.split(".")[0] in ("typer", "click")):
                assert not any(part.startswith("_") for part in name.split(".")), (
                    f"{source.name} imports private module {name}"
                )


def test_typer_version_within_pinned_range() -> None:
    """pyproject.toml's typer range is the one these tests ran on."""
    import tomllib
    from importlib.metadata import version
    from pathlib import Path

    from packaging.requirements import Requirement

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    (typer_req,) = [Requirement(d) for d in deps if d.startswith("typer")]
    assert typer_req.specifier.contains(version("typer"))
    assert "<" in str(typer_req.specifier)  # an upper bound: the tested range


def test_each_command_runs_from_its_own_module_with_the_same_help(capsys) -> None:
    """A run builds only the module of its command (COMMAND_MODULES, issue 15 item 4):
    the table names every command of the whole application, and each command's help is
    the same when built alone as in the whole application."""
    import typer

    from frfid_cli.app import COMMAND_MODULES, _command_for, app

    full = typer.main.get_command(app)
    assert set(COMMAND_MODULES) == set(full.commands)  # type: ignore[attr-defined]
    for name in sorted(COMMAND_MODULES):
        alone = _command_for([name])
        assert set(alone.commands) < set(full.commands)  # type: ignore[attr-defined]
        helps = []
        for command in (full, alone):
            sub = command.commands[name]  # type: ignore[attr-defined]
            ctx = sub.make_context(f"frfid {name}", ["--help"], resilient_parsing=True)
            helps.append(ctx.get_help())
        assert helps[0] == helps[1], name
        if hasattr(full.commands[name], "commands"):  # a group (analyze): its subcommands
            assert set(full.commands[name].commands) == set(alone.commands[name].commands)


def test_a_command_run_alone_reports_usage_errors_like_the_whole_application(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["show"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Usage: frfid show" in err and err.strip().splitlines()[-1].startswith(
        "frfid: error: frfid show:")


_EXIT_PROBE = """
import atexit, sys, threading, time
from frfid_cli.app import main

class Teardown:
    def __del__(self):  # runs only in the interpreter's teardown of this module
        sys.__stderr__.write("TEARDOWN\\n")

probe = Teardown()
late = []
worker = threading.Thread(target=lambda: (time.sleep(0.3), late.append(1)))
worker.start()  # a non-daemon thread still working when the command returns
atexit.register(lambda: print("ATEXIT", len(late)))
sys.argv[0] = "frfid"
main()
"""


@pytest.mark.parametrize(("argv", "code", "out"), [
    (["--version"], 0, "frfid "),
    (["measure", "--robot", "nosuch"], 2, ""),
])
def test_the_console_entry_ends_the_process_without_teardown(tmp_path, argv, code, out) -> None:
    """Run as the console script (``main()`` reading the process's command line), frfid
    waits for the non-daemon threads, runs the atexit functions, flushes its output and
    exits with the command's status, skipping the interpreter's teardown (issue 15
    item 4); ``main(argv)`` keeps raising SystemExit (the tests above)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", _EXIT_PROBE, *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == code, proc.stderr
    assert proc.stdout.startswith(out)
    assert proc.stdout.rstrip().endswith("ATEXIT 1")  # the thread finished, then atexit
    assert "TEARDOWN" not in proc.stderr
    if code:
        assert proc.stderr.strip().splitlines()[-1].startswith("frfid: error: ")
