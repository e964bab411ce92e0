"""Helpers of the hostile-case tests (full disk, signals, concurrent writers).

Used by tests/test_reliability_files.py (the file layer, frfid.fileformat) and
tests/test_analyze_files.py (the same cases through ``frfid analyze``).
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["REPO", "file_size_limit", "run_code", "temps", "wait_for"]

REPO = Path(__file__).resolve().parents[1]


def run_code(code: str, *args: str, preexec: Callable[[], None] | None = None,
             env: dict[str, str] | None = None, timeout: float = 60
             ) -> subprocess.CompletedProcess:
    """Run ``python -c code args...`` in the repository, output captured as text."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True,
        preexec_fn=preexec, env={**os.environ, **(env or {})}, timeout=timeout, cwd=REPO,
    )


def temps(folder: Path) -> list[Path]:
    """frfid's temporary files (``.<name>.<pid>.<random>.tmp.h5``) in ``folder``."""
    return sorted(p for p in folder.iterdir() if p.name.endswith(".tmp.h5"))


def file_size_limit(n_bytes: int, default_sigxfsz: bool = False) -> Callable[[], None]:
    """A ``preexec_fn``: RLIMIT_FSIZE of ``n_bytes`` (like ``ulimit -f``; writes past it
    fail with EFBIG). With ``default_sigxfsz`` SIGXFSZ is reset to its default action
    (kill), as a shell leaves it: the command itself must ignore it."""
    def pre() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))
        if default_sigxfsz:
            signal.signal(signal.SIGXFSZ, signal.SIG_DFL)
    return pre


def wait_for(path: Path, proc: subprocess.Popen | None = None, timeout_s: float = 60) -> bool:
    """Wait until ``path`` exists (False on timeout or when ``proc`` ended first)."""
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
            return False
        time.sleep(0.02)
    return True
