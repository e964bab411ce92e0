"""``frfid show``: a readable summary of any frfid file, and the same as JSON.

:func:`describe` gathers what a file holds, group by group, from each store's own
summary (:func:`frfid.measure.store.describe_file` for the measurement groups and
anything unknown, :func:`frfid.tune.store.describe_tunes` for ``/tune``,
:func:`frfid.simulate.store.describe_results` for a results file); :func:`summary_lines`
turns that into the lines the CLI prints.

Examples
--------
>>> info = describe("data/slave.h5")  # doctest: +SKIP
>>> print("\\n".join(summary_lines(info)))  # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from frfid.util import attr_text

__all__ = ["describe", "format_metric", "strict_json", "summary_lines"]


def describe(path: str | Path) -> dict[str, Any]:
    """What an frfid file holds, as a JSON-ready dict.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        :func:`frfid.measure.store.describe_file`'s dict, with ``contents["tune"]``
        replaced by :func:`frfid.tune.store.describe_tunes` (per joint) and, for a
        results file, ``results`` (:func:`frfid.simulate.store.describe_results`).

    Raises
    ------
    FrfidError
        Missing file, not HDF5, or a group that does not read.
    """
    from frfid.measure.store import describe_file

    info = describe_file(path)
    contents = info.get("contents", {})
    if "tune" in contents:
        from frfid.tune.store import describe_tunes

        contents["tune"] = {"joints": describe_tunes(path)}
    if info.get("kind") == "results" or _root_kind(path) == "results":
        from frfid.simulate.store import describe_results

        info["kind"] = "results"
        info["results"] = describe_results(path)
        for env in info["results"]["environments"]:
            contents.pop(env, None)
        info["groups"] = [g for g in info.get("groups", []) if g not in info["results"][
            "environments"]]
    return strict_json(info)


def _root_kind(path: str | Path) -> str | None:
    from frfid.fileformat import open_for_reading

    with open_for_reading(Path(path)) as f:
        kind = f.attrs.get("kind")
    return attr_text(kind)


def strict_json(value: Any) -> Any:
    """NaN/inf -> None, so that ``--json`` is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def summary_lines(info: dict[str, Any]) -> list[str]:
    """The lines ``frfid show`` prints for :func:`describe`'s dict."""
    return _describe_lines(info)


def _describe_lines(info: dict[str, Any]) -> list[str]:
    head = f"{info['file']}:"
    if info.get("format") == "frfid":
        head += f" frfid format {info.get('format_version')}"
    else:
        head += " HDF5 (no frfid root attrs)"
    for key, label in (("robot", "robot"), ("created", "created"), ("frfid_version", "frfid")):
        if key in info:
            head += f", {label} {info[key]}"
    lines = [head]
    if "results" in info:
        lines += _results_lines(info["results"])
    contents = info.get("contents", {})
    order = ["robot", "experiment", "controller", "frf", "fit", "tune"]
    groups = sorted(info.get("groups", []), key=lambda g: (order.index(g) if g in order else 99, g))
    for group in groups:
        entry = contents.get(group)
        if group == "robot" and isinstance(entry, dict) and "chars" in entry:
            text = entry.get("name") or "?"
            if entry.get("description"):
                text += f": {entry['description']}"
            lines.append(f"/robot: {text}")
        elif group == "experiment":
            lines += _experiment_lines(entry)
        elif group == "controller":
            lines.append("/controller: measurement controller C(s) = num/den per joint")
            for k, v in entry.items():
                disc = f", discrete form at {v['fs_hz']:g} Hz" if "fs_hz" in v else ""
                lines.append(f"    {k}: {_poly(v.get('num'))} / {_poly(v.get('den'))}{disc}")
        elif group == "frf":
            lines += _frf_lines(entry)
        elif group == "fit" and isinstance(entry, dict) and "members" in entry:
            lines += _fit_lines(entry)
        elif group == "tune" and isinstance(entry, dict) and "joints" in entry:
            lines += _tune_lines(entry["joints"])
        else:
            lines += _generic_lines(group, entry)
    return lines


def _experiment_lines(e: dict[str, Any]) -> list[str]:
    joints = e.get("joints", [])
    line = f"/experiment: {len(joints)} experiment(s), joint(s) {', '.join(map(str, joints))}"
    if "samples" in e:
        line += f"; {e['samples']} samples x {e.get('channels', '?')} channels"
    if e.get("fs_hz") is not None:
        line += f"; fs {e['fs_hz']:g} Hz, {e.get('duration_s', 0):g} s each"
    out = [line, f"    excitation: {_kv(e.get('excitation') or {})}"]
    from frfid.measure.store import described_request

    request = described_request(e)
    if request is not None:
        out.append(
            f"    request: robot {request.get('robot')} (file sha256 "
            f"{str(request.get('robot_sha256', ''))[:12]}), seed {request.get('seed')}; "
            f"fingerprint {str(e.get('request_fingerprint', ''))[:12]} (frfid pipeline "
            "reuses the file for the same request)"
        )
    extra = {k: v for k, v in e.items()
             if k not in ("fs_hz", "duration_s", "joints", "excitation", "samples", "channels",
                          "request", "request_fingerprint")}
    if extra:
        out.append(f"    {_kv(extra)}")
    return out


def _frf_lines(e: dict[str, Any]) -> list[str]:
    shape = "x".join(str(s) for s in e.get("shape", [])) or "?"
    line = f"/frf: {shape} FRF, {e.get('lines', '?')} lines"
    if "freq_min_hz" in e:
        line += f", {e['freq_min_hz']:.4g}..{e['freq_max_hz']:.4g} Hz"
    out = [line, f"    datasets: {', '.join(e.get('datasets', []))}"]
    settings = dict(e.get("settings") or {})
    routes = settings.pop("routes", None)
    out.append(f"    settings: {_kv(settings)}")
    if isinstance(routes, dict):
        out += [f"    {name}: {text}" for name, text in routes.items()]
    for row in e.get("bla") or []:
        out.append(f"    BLA {row['element']}: median std/|H| noise {row['noise_rel_median']:.2%},"
                   f" nonlinear distortion {row['nonlinear_rel_median']:.2%}")
    return out


def _fit_lines(e: dict[str, Any]) -> list[str]:
    """One line per fitted element: model, parameters +- std, band, weighting, quality."""
    attrs = e.get("attrs") or {}
    out = [f"/fit: {len(e['members'])} fitted element(s), created {attrs.get('created', '?')}"]
    if attrs.get("settings"):
        out.append(f"    settings: {_kv(attrs['settings'])}")
    for name, sub in e["members"].items():
        a = (sub.get("attrs") or {}) if isinstance(sub, dict) else {}
        if "form" not in a:
            out += _generic_lines(name, sub, "    ")
            continue
        params = " ".join(f"{k}={p['value']:.4g}±{p['std']:.2g}"
                          for k, p in (a.get("params") or {}).items())
        band = a.get("band_hz") or a.get("band") or [float("nan")] * 2
        chi2 = a.get("chi2")
        chi = "-" if chi2 is None or chi2 != chi2 else f"{chi2:.3g} ({a.get('verdict', '?')})"
        out.append(
            f"    {name}: {a['form']} (order {a.get('order', '?')}): {params}; band"
            f" {band[0]:.3g}-{band[1]:.3g} Hz ({a.get('band_rule', '?')}), weighting"
            f" {a.get('weighting', '?')}, ARE {a.get('are', float('nan')):.2%},"
            f" MRE {a.get('mre', float('nan')):.2%}, chi2 {chi}"
        )
    for name, reason in (attrs.get("skipped") or {}).items():
        out.append(f"    {name}: not fitted: {reason}")
    return out


def _generic_lines(name: str, e: Any, indent: str = "") -> list[str]:
    if not isinstance(e, dict):
        return [f"{indent}/{name}: {json.dumps(e, default=str)}"]
    if "shape" in e and "dtype" in e:
        return [f"{indent}/{name}: {tuple(e['shape'])} {e['dtype']}"]
    out = [f"{indent}/{name}:"]
    if "attrs" in e:
        out.append(f"{indent}    {_kv(e['attrs'])}")
    members = e.get("members")
    if isinstance(members, dict):
        for child, sub in members.items():
            out += _generic_lines(child, sub, indent + "    ")
    elif members:
        out.append(f"{indent}    members: {', '.join(members)}")
    return out


def _kv(d: dict[str, Any]) -> str:
    return " ".join(
        f"{k}={v if isinstance(v, str) else json.dumps(v, default=str)}" for k, v in d.items()
    )


def _poly(coeffs: Any) -> str:
    if not coeffs:
        return "?"
    return "[" + " ".join(f"{c:.4g}" for c in coeffs) + "]"


def _g(value: Any, fmt: str = ".3g", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:{fmt}}{unit}"


def _tune_lines(joints: dict[str, Any]) -> list[str]:
    """Per joint: the controller, crossover and margins, step metrics, discrete form."""
    out = [f"/tune: {len(joints)} tuned joint controller(s)"]
    for name, j in joints.items():
        p = j["controller"]["params"]
        flag = "" if j.get("feasible", True) else " (INFEASIBLE target)"
        out.append(
            f"    {name}: designed on the {j.get('designed_on', '?')} ({j.get('origin')}), "
            f"target {_g(j.get('bandwidth_hz'), 'g')} Hz / "
            f"{_g(j.get('phase_margin_target_deg'), 'g')} deg{flag}"
        )
        if "k_nm_per_rad" in p and "fz_hz" in p:
            out.append(
                "        C(s) = k (s/wz+1)/(s/wp+1) (s+wi)/s 1/(s/wlp+1): "
                f"k {_g(p.get('k_nm_per_rad'), '.4g')} N m/rad, fz {_g(p.get('fz_hz'), '.4g')}"
                f" Hz, fp {_g(p.get('fp_hz'), '.4g')} Hz, fi {_g(p.get('fi_hz'), '.4g')} Hz, "
                f"flp {_g(p.get('flp_hz'), '.4g')} Hz"
            )
        chain = j["controller"].get("chain")
        if chain:
            kinds = [e.get("kind", "?") for e in chain.get("elements", [])]
            out.append(f"        chain: {' * '.join(kinds)}")
        out.append(
            f"        crossover {_g(j.get('crossover_hz'), '.4g', ' Hz')}, phase margin "
            f"{_g(j.get('phase_margin_deg'), '.1f', ' deg')} (sampled "
            f"{_g(j.get('phase_margin_sampled_deg'), '.1f', ' deg')}), gain margins upper "
            f"{_g(j.get('gain_margin_upper_db'), '.1f', ' dB')} / lower "
            f"{_g(j.get('gain_margin_lower_db'), '.1f', ' dB')}, peak sensitivity Ms "
            f"{_g(j.get('peak_sensitivity_db'), '.2f', ' dB')} (modulus margin 1/Ms "
            f"{_g(j.get('modulus_margin'), '.3f')}), closed-loop bandwidth "
            f"{_g(j.get('closed_loop_bandwidth_hz'), '.3g', ' Hz')}"
        )
        step = j.get("step")
        if step:
            from frfid.tune.step import step_line

            out.append("        " + step_line(step))
        d = j["discrete"]
        out.append(
            f"        C(z), {d.get('method')} at {_g(d.get('rate_hz'), 'g', ' Hz')}: "
            f"num {_poly(d.get('num'))} / den {_poly(d.get('den'))}"
        )
        for w in j.get("warnings", []):
            out.append(f"        warning: {w}")
    return out


def format_metric(value: Any, unit: str) -> str:
    """A metric with its unit as printed (m as mm, rad as mrad)."""
    if value is None:
        return "-"
    if unit == "m":
        return f"{1e3 * value:.3g} mm"
    if unit == "rad":
        return f"{1e3 * value:.3g} mrad"
    if unit == "N":
        return f"{value:.3g} N"
    if unit == "%":
        return f"{value:.3g} %"
    return f"{value:.3g}"


def _results_lines(r: dict[str, Any]) -> list[str]:
    """The metrics table: one row per metric, one column per environment."""
    s = r.get("settings") or {}
    envs = r.get("environments") or {}
    out = [
        f"results of scenario {r.get('scenario')!s}: plant {s.get('plant')}, control rate "
        f"{_g(s.get('rate_hz'), 'g', ' Hz')}, seed {s.get('seed')}; "
        + ", ".join(f"{env} {e['duration_s']:g} s ({e['samples']} samples)"
                    for env, e in envs.items())
    ]
    inputs = s.get("inputs") or {}
    if inputs:
        out.append("    models: " + "; ".join(f"{k} {v}" for k, v in inputs.items()))
    rows: dict[str, dict[str, str]] = {}
    for env, e in envs.items():
        for m in e["metrics"]:
            rows.setdefault(m["label"], {})[env] = format_metric(m["value"], m["unit"])
        pen = e.get("penetration_m") or {}
        rows.setdefault("penetration master / slave", {})[env] = (
            f"{format_metric(pen.get('master'), 'm')} / {format_metric(pen.get('slave'), 'm')}")
        rows.setdefault("one contact per touch", {})[env] = {
            True: "yes", False: "NO", None: "-"}[e.get("one_contact_per_touch")]
        rows.setdefault("energy-balance drift ok", {})[env] = {
            True: "yes", False: "NO", None: "-"}[e.get("energy_drift_ok")]
    width = max((len(k) for k in rows), default=10)
    cols = list(envs)
    colw = [max(len(c), *(len(rows[k].get(c, "-")) for k in rows)) for c in cols]
    out.append("    " + "metric".ljust(width) + "  " + "  ".join(
        c.rjust(w) for c, w in zip(cols, colw, strict=True)))
    for label, vals in rows.items():
        out.append("    " + label.ljust(width) + "  " + "  ".join(
            vals.get(c, "-").rjust(w) for c, w in zip(cols, colw, strict=True)))
    return out
