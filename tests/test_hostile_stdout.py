"""The console entry's output and exit under hostile conditions (hos26, a pass over stop
25's fast exit: ``os._exit`` after the threads, atexit and the streams' flush): a full disk
and ``ulimit -f`` under ``frfid ... > FILE``, a closed pipe, the whole output through a file
and a pipe, a signal while the exit waits for a thread. Each failure case failed before its
fix (docs/RELIABILITY.md); none depends on timings.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest
from hostile import REPO, file_size_limit

V2_FILE = REPO / "tests" / "data" / "format_v2_slave.h5"

# the console script: main() reading the process's own command line (the fast exit)
_CONSOLE = "import sys\nfrom frfid_cli.app import main\nsys.argv[0] = 'frfid'\nmain()\n"
# the same, with a standard output buffer larger than the output: the text is written by
# the exit's flush only (a short --json under a plain `> FILE`)
_BUFFERED = (
    textwrap.dedent("""
    import io, sys
    sys.stdout = io.TextIOWrapper(io.BufferedWriter(io.FileIO(1, "w", closefd=False),
                                                    buffer_size=1 << 22), encoding="utf-8")
""")
    + _CONSOLE
)


def _console(code: str, args: list[str], stdout, preexec=None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
        preexec_fn=preexec,
        timeout=300,
    )


def _one_line_error(proc: subprocess.CompletedProcess, what: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("frfid: error: standard output: cannot write (") and what in lines[0]


@pytest.mark.parametrize(
    ("code", "args"),
    [
        (_CONSOLE, ["--version"]),  # typer.echo, flushed at once
        (_CONSOLE, ["show", str(V2_FILE)]),  # rich's console, flushed per line
        (_BUFFERED, ["show", str(V2_FILE), "--json"]),  # only the exit's flush writes
    ],
    ids=["echo", "rich", "exit-flush"],
)
def test_a_full_disk_on_stdout_is_one_line(code, args) -> None:
    """``frfid ... > FILE`` on a full disk: one line naming the standard output, exit 2
    (was a traceback, exit 1; or, when only the fast exit's flush wrote, exit 120 and not a
    word: the interpreter's "Exception ignored" report is skipped by os._exit)."""
    with open("/dev/full", "w") as full:
        proc = _console(code, args, full)
    _one_line_error(proc, "ENOSPC")


def test_a_file_size_limit_on_stdout_is_one_line(tmp_path) -> None:
    """``ulimit -f`` under ``frfid show --json > out.json`` (SIGXFSZ at its default action:
    the CLI ignores it): one line, EFBIG, exit 2."""
    with open(tmp_path / "out.json", "w") as out:
        proc = _console(
            _CONSOLE,
            ["show", str(V2_FILE), "--json"],
            out,
            preexec=file_size_limit(1024, default_sigxfsz=True),
        )
    _one_line_error(proc, "EFBIG")


@pytest.mark.parametrize("code", [_CONSOLE, _BUFFERED], ids=["during", "exit-flush"])
def test_a_closed_pipe_is_quiet_and_not_success(code) -> None:
    """``frfid show FILE --json | head -c 0``: the reader is gone; frfid exits non-zero
    without a traceback or a message (click's exit 1 during the command; the fast exit's
    flush used to give 120)."""
    r, w = os.pipe()
    os.close(r)
    try:
        proc = _console(code, ["show", str(V2_FILE), "--json"], w)
    finally:
        os.close(w)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip() == ""


def test_the_console_entry_still_writes_everything_to_a_pipe_and_a_file(tmp_path) -> None:
    """Held: the fast exit flushes what the command printed (a file and a pipe both get
    the whole --json, which is more than the stream's buffer)."""
    with open(tmp_path / "out.json", "w") as out:
        proc = _console(_BUFFERED, ["show", str(V2_FILE), "--json"], out)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "out.json").read_text()
    piped = _console(_CONSOLE, ["show", str(V2_FILE), "--json"], subprocess.PIPE)
    assert piped.returncode == 0 and piped.stdout == text
    import json

    assert json.loads(text)["file"].endswith("format_v2_slave.h5")


_WAITS_AT_EXIT = (
    textwrap.dedent("""
    import signal, sys, threading, time

    def late():  # a non-daemon thread still working when the command has returned
        # the signals go to the main thread (a process-directed signal may land on any
        # thread that does not block it: this one's would not wake the main thread)
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        while threading.main_thread().is_alive():  # until the exit waits for it
            time.sleep(0.01)
        sys.__stderr__.write("WAITING\\n")
        sys.__stderr__.flush()
        threading.Event().wait()

    threading.Thread(target=late).start()
""")
    + _CONSOLE
)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_the_exit_waits_is_the_signals_exit(sig) -> None:
    """Ctrl-C or SIGTERM while the fast exit waits for the threads (or the atexit
    functions): exit 128 + signal and one line, as during the command (was the
    Interrupted traceback, exit 1)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen(
        [sys.executable, "-c", _WAITS_AT_EXIT, "--version"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )
    try:
        assert proc.stderr.readline() == "WAITING\n"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    assert out.startswith("frfid ")
    assert "Traceback" not in err and err.strip().splitlines() == [
        f"frfid: interrupted ({sig.name}); no file was changed by the unfinished step"
    ]
