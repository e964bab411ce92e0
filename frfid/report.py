"""``frfid report``: one self-contained HTML page of a pipeline run or any set of frfid files.

The page holds, per file, the ``frfid show`` summary, the figures (embedded as base64
PNG: the page has no external resource and can be mailed as it is) and, for a results
file, the metrics table; and a provenance section: every file's robot, robot file
SHA-256, seed, creation time and frfid version, plus the versions of Python and the
libraries that made the page.

Examples
--------
>>> page = build_report(["data", "results"])  # doctest: +SKIP
>>> write_report(["data", "results"], "report.html")  # doctest: +SKIP
PosixPath('report.html')
"""

from __future__ import annotations

import base64
import html
import io
import os
import platform
import tempfile
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from frfid.errors import FrfidError
from frfid.util import attr_text

__all__ = ["REPORT_LIBRARIES", "build_report", "find_frfid_files", "write_report"]

#: libraries whose versions the provenance section lists
REPORT_LIBRARIES = ("frfid", "numpy", "scipy", "control", "matplotlib", "h5py", "numba")

_SKIP_DIRS = {".venv", ".git", "__pycache__", "node_modules"}

Message = Callable[[str], None]


def find_frfid_files(paths: Sequence[str | Path]) -> list[Path]:
    """The frfid files named by ``paths``: files as given, folders searched for ``*.h5``.

    A folder is searched two levels deep (``DIR/*.h5``, ``DIR/*/*.h5``: a pipeline run's
    ``data/`` and ``results/``), skipping hidden folders and virtual environments. Files
    that are not frfid files (no root attr ``format = "frfid"``) are left out.

    Raises
    ------
    FrfidError
        A path does not exist, or no frfid file was found.
    """
    import h5py

    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise FrfidError(f"{p}: not found (expected an frfid file or a folder)")
        if p.is_file():
            found.append(p)
            continue
        for depth in ("*.h5", "*/*.h5"):
            for f in sorted(p.glob(depth)):
                if not any(part in _SKIP_DIRS or part.startswith(".")
                           for part in f.relative_to(p).parts[:-1]):
                    found.append(f)
    out = []
    for f in dict.fromkeys(found):
        try:
            with h5py.File(f, "r") as h:
                fmt = h.attrs.get("format")
        except OSError:
            if f in map(Path, paths):
                raise FrfidError(f"{f}: not an HDF5 file") from None
            continue
        if attr_text(fmt) == "frfid":
            out.append(f)
        elif f in map(Path, paths):
            raise FrfidError(f"{f}: not an frfid file (root attr format is not 'frfid')")
    if not out:
        names = ", ".join(str(p) for p in paths)
        raise FrfidError(f"{names}: no frfid files found (run frfid pipeline first)")
    return out


def _png(fig: Any, dpi: int = 80) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return base64.b64encode(buf.getvalue()).decode()


def _figure_html(title: str, fig: Any) -> str:
    return (f'<figure><img alt="{html.escape(title)}" src="data:image/png;base64,{_png(fig)}">'
            f"<figcaption>{html.escape(title)}</figcaption></figure>")


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for lib in REPORT_LIBRARIES:
        try:
            out[lib] = version(lib)
        except PackageNotFoundError:
            out[lib] = "not installed"
    return out


def _provenance_row(path: Path, info: dict[str, Any]) -> dict[str, str]:
    from frfid.measure.store import described_request

    exp = info.get("contents", {}).get("experiment") or {}
    request = described_request(exp) or {}
    results = info.get("results") or {}
    seed = request.get("seed", exp.get("seed"))
    if results:
        seed = (results.get("settings") or {}).get("seed")
    robot_text = (info.get("contents", {}).get("robot") or {})
    return {
        "file": str(path),
        "kind": "results" if results else "measurement",
        "robot": str(info.get("robot", "")),
        "robot file": (robot_text.get("description") or "")[:80],
        "robot file sha256": str(request.get("robot_sha256", ""))[:16] or "-",
        "seed": "-" if seed is None else str(seed),
        "created": str(info.get("created", "")),
        "frfid": str(info.get("frfid_version", "")),
    }


def _table(rows: list[dict[str, str]]) -> str:
    if not rows:
        return ""
    cols = list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in cols) + "</tr>"
        for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _metrics_table(info: dict[str, Any]) -> str:
    from frfid.describe import format_metric

    r = info["results"]
    envs = r["environments"]
    rows: dict[str, dict[str, str]] = {}
    for env, e in envs.items():
        for m in e["metrics"]:
            rows.setdefault(m["label"], {"metric": m["label"]})[env] = format_metric(
                m["value"], m["unit"])
    return (f"<h3>metrics ({html.escape(str(r.get('scenario')))} scenario)</h3>"
            + _table([{"metric": v["metric"], **{env: v.get(env, "-") for env in envs}}
                      for v in rows.values()]))


_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;padding:0 1em;
color:#222}
h1{font-size:1.5em}h2{font-size:1.25em;border-bottom:1px solid #ccc;margin-top:2em}
h3{font-size:1.05em}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:.8em;line-height:1.3}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.2em .5em;text-align:left}
th{background:#eee}
figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}
"""


def build_report(
    paths: Sequence[str | Path], *, title: str | None = None, message: Message | None = None
) -> str:
    """The HTML page (a string) for the frfid files under ``paths``.

    Parameters
    ----------
    paths : sequence of str or Path
        frfid files and/or folders (see :func:`find_frfid_files`).
    title : str, optional
        Page title (default: "frfid report").
    message : callable, optional
        ``message(text)``: one line per file drawn.

    Returns
    -------
    str
        A complete HTML document with every figure embedded.
    """
    import matplotlib

    from frfid.describe import describe, summary_lines
    from frfid.figures import file_figures

    with matplotlib.rc_context({"figure.max_open_warning": 0}):
        files = find_frfid_files(paths)
        say = message or (lambda text: None)
        sections: list[str] = []
        provenance: list[dict[str, str]] = []
        for path in files:
            say(f"report: {path}")
            info = describe(path)
            provenance.append(_provenance_row(path, info))
            body = [f'<h2 id="{html.escape(path.stem)}">{html.escape(str(path))}</h2>',
                    "<pre>" + html.escape("\n".join(summary_lines(info))) + "</pre>"]
            if "results" in info:
                body.append(_metrics_table(info))
            for name, fig in file_figures(path).items():
                body.append(_figure_html(name.replace("_", " "), fig))
            sections.append("".join(body))
    versions = _versions()
    now = datetime.now(UTC).isoformat(timespec="seconds")
    heading = html.escape(title or "frfid report")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{heading}</title><style>{_CSS}</style></head><body>"
        f"<h1>{heading}</h1><p>made {now} by frfid {html.escape(versions['frfid'])} from "
        f"{len(files)} file(s).</p>"
        "<h2 id=\"provenance\">provenance</h2>" + _table(provenance)
        + "<h3>software</h3>" + _table([versions])
        + "".join(sections) + "</body></html>\n"
    )


def write_report(
    paths: Sequence[str | Path], out: str | Path, *, title: str | None = None,
    message: Message | None = None,
) -> Path:
    """Write :func:`build_report`'s page to ``out`` atomically (temp file, then replace).

    Raises
    ------
    FrfidError
        No frfid files, or ``out`` cannot be written.
    """
    out = Path(out)
    page = build_report(paths, title=title, message=message)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(page)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600: a page is for sharing
        os.replace(tmp, out)
    except OSError as exc:
        raise FrfidError(f"{out}: cannot write ({exc.strerror or exc})") from None
    return out
