"""The report page: ``RUN_DIR/report/index.html`` with the PNGs of loopback/report/plots.py beside it.

The page holds the :func:`~loopback.report.metrics.summarise` table, what
is missing from the run, one section per plot, a table per UAV and the
defects found against the ground truth; it opens from the file system.
"""

from __future__ import annotations

import html
import json
import math
import pathlib
import shutil
from typing import Any

import numpy as np

from .metrics import flight_metrics, percentiles, score_defects, summarise
from .plots import PLOTS
from .read import Run, load_run

#: the live view's screenshot the loopback leaves in the run directory (loopback/screenshot.py)
VIEW_SCREENSHOT = "view-screenshot.png"
_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:3px 8px;font-size:.9em}th{background:#f3f3f3}
img{max-width:100%;border:1px solid #eee}.miss{color:#a40}.ok{color:#070}.bad{color:#b00}"""


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return f"{len(v)} files"
    return str(v)


def _defect_table(run: Run) -> str:
    sc = score_defects(run)
    rows = ["<tr><th>truth id</th><th>kind</th><th>true ENU (m)</th><th>size (m)</th>"
            "<th>found ENU (m)</th><th>found kind</th><th>distance (m)</th><th>photos</th></tr>"]
    vec = lambda p: "(" + ", ".join(f"{x:.2f}" for x in p) + ")"  # noqa: E731
    if sc is None:
        for m in run.merged:
            rows.append(f"<tr><td>—</td><td>—</td><td>—</td><td>{m.size_m:.2f}</td><td>{vec(m.pos_enu_m)}</td>"
                        f"<td>{html.escape(m.kind)}</td><td>—</td><td>{len(m.photo_ids)}</td></tr>")
        return "<table>" + "".join(rows) + "</table>"
    by_truth = {i: (j, d) for i, j, d in sc.matches}
    for i, t in enumerate(run.truth):
        kind = getattr(t.kind, "value", t.kind)
        if i in by_truth:
            j, d = by_truth[i]
            m = run.merged[j]
            rows.append(f"<tr><td>{t.id}</td><td>{kind}</td><td>{vec(t.pos_enu_m)}</td><td>{t.size_m:.2f}</td>"
                        f"<td>{vec(m.pos_enu_m)}</td><td>{html.escape(m.kind)}</td>"
                        f"<td class=ok>{d:.3f}</td><td>{len(m.photo_ids)}</td></tr>")
        else:
            rows.append(f"<tr><td>{t.id}</td><td>{kind}</td><td>{vec(t.pos_enu_m)}</td><td>{t.size_m:.2f}</td>"
                        "<td class=bad>not found</td><td></td><td></td><td></td></tr>")
    matched = {j for _, j, _ in sc.matches}
    for j, m in enumerate(run.merged):
        if j not in matched:
            rows.append(f"<tr><td class=bad>false positive</td><td></td><td></td><td>{m.size_m:.2f}</td>"
                        f"<td>{vec(m.pos_enu_m)}</td><td>{html.escape(m.kind)}</td><td></td>"
                        f"<td>{len(m.photo_ids)}</td></tr>")
    return (f"<p>{sc.true_positives} of {sc.n_truth} true defects found (recall {sc.recall:.2f}); "
            f"{sc.true_positives} of {sc.n_found} found defects are real (precision {sc.precision:.2f}). "
            "A match is the same kind within 0.15 m + half the true size (rcu.detect.score).</p>"
            "<table>" + "".join(rows) + "</table>")


def _uav_table(run: Run) -> str:
    """Per UAV: log files, states, shape error, keeper samples and error, photos captured and
    acknowledged, last phase."""
    if not run.agents:
        return ""
    fm = flight_metrics(run)
    shape = {u: fm.shape_m[:, n] for n, u in enumerate(fm.uav_ids)} if fm is not None and fm.n_samples else {}
    rows = ["<h2>Per UAV</h2><table><tr><th>UAV</th><th>log files</th><th>own states</th>"
            "<th>shape error RMS (m)</th><th>keeper samples</th><th>keeper err_m RMS (m)</th>"
            "<th>photos captured</th><th>photos acked</th>"
            "<th>ack latency p50 (ms)</th><th>stalls (worst, s)</th><th>last phase</th></tr>"]
    for uid, a in sorted(run.agents.items()):
        err = np.array([k[1] for k in a.keeper], float)
        rms = f"{math.sqrt(float(np.nanmean(err ** 2))):.3f}" if err.size else "—"
        srms = f"{math.sqrt(float(np.mean(shape[uid] ** 2))):.3f}" if uid in shape else "—"
        lat = percentiles([1e3 * v for v in a.acks.values()])
        last = max(a.phases)[2] if a.phases else "—"
        rows.append(f"<tr><td>uav{uid}</td><td>{len(a.files)}</td><td>{len(a.own_states)}</td><td>{srms}</td>"
                    f"<td>{len(a.keeper)}</td><td>{rms}</td><td>{len(a.photos)}</td><td>{len(a.acks)}</td>"
                    f"<td>{lat['p50'] if lat else '—'}</td>"
                    f"<td>{len(a.stalls)}{f' ({max(a.stalls):.2f})' if a.stalls else ''}</td>"
                    f"<td>{html.escape(last)}</td></tr>")
    return "".join(rows) + "</table>"


def write_report(run_dir: str | pathlib.Path, out_dir: str | pathlib.Path | None = None,
                 mission_file: str | pathlib.Path | None = None) -> pathlib.Path:
    """Write ``index.html`` and its PNGs into ``out_dir`` (default
    RUN_DIR/report); returns the index path."""
    run = load_run(run_dir, mission_file)
    out = pathlib.Path(out_dir) if out_dir else run.run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(run_dir, run)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for old in out.glob("*.png"):   # a plot that fails now must not show an old run's picture
        old.unlink()
    sections: list[tuple[str, str, str | None, str]] = []  # title, intro, png, note
    for title, intro, fn in PLOTS:
        try:
            png, note = fn(run, out)
        except Exception as exc:  # noqa: BLE001 - one broken plot must not lose the report
            png, note = None, f"plot failed: {type(exc).__name__}: {exc}"
        sections.append((title, intro, png, note))
    name = run.plan.mission_id if run.plan is not None else (run.mission.id if run.mission else run.run_dir.name)
    parts = [f"<!doctype html><html><head><meta charset=utf-8><title>SkyNet report {html.escape(name)}</title>"
             f"<style>{_CSS}</style></head><body><h1>SkyNet mission report: {html.escape(name)}</h1>",
             f"<p>Run directory <code>{html.escape(str(run.run_dir))}</code>; "
             f"{len(run.agents)} UAV logs, {len(run.mcap_files)} MCAP files.</p>",
             "<h2>Summary</h2><table>"]
    parts += [f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>" for k, v in summary.items()]
    parts.append("</table>")
    if run.missing:
        parts.append("<h2>Missing from this run</h2><ul>"
                     + "".join(f"<li class=miss>{html.escape(m)}</li>" for m in run.missing) + "</ul>")
    for title, intro, png, note in sections:
        parts.append(f"<h2>{html.escape(title)}</h2><p>{html.escape(intro)}</p>")
        if png:
            parts.append(f'<p><img src="{html.escape(png)}" alt="{html.escape(title)}"></p>')
        if note:
            parts.append(f"<p class=miss>{html.escape(note)}</p>")
    shot = run.run_dir / VIEW_SCREENSHOT
    if shot.is_file():
        shutil.copyfile(shot, out / VIEW_SCREENSHOT)
        parts.append("<h2>Live view, mid-flight</h2><p>The operator page of <code>skynet view</code> "
                     "while the formation flew, as the loopback saw it in headless Chromium.</p>"
                     f'<p><img src="{VIEW_SCREENSHOT}" alt="live view mid-flight"></p>')
    parts.append(_uav_table(run))
    parts.append("<h2>Defects found against the ground truth</h2>")
    parts.append(_defect_table(run) if (run.merged or run.truth) else
                 "<p class=miss>No defects found and no ground truth.</p>")
    parts.append("</body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts))
    return index
