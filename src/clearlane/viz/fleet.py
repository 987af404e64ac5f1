"""The fleet report of ``clearlane batch``: one HTML page over every clip."""

from __future__ import annotations

import html
from pathlib import Path

from ..io.writers import write_text


def _pct(v) -> str:
    return "" if v is None else f"{100 * v:.1f} %"


def _num(v, fmt: str = ".1f") -> str:
    return "" if v is None else format(v, fmt)


def write_fleet_report(path: str | Path, summary: dict) -> Path:
    """Write ``path`` (``fleet.html``): totals, a row per clip (frames, lanes found, rain
    share, frames/s, links to its report and video) and the failures with their errors.

    Links are relative to the page, so the output folder can be moved or served as a whole.
    """
    path = Path(path)
    root = path.parent.resolve()

    def link(target: str | None, text: str) -> str:
        if not target:
            return ""
        p = Path(target).resolve()
        href = p.relative_to(root).as_posix() if p.is_relative_to(root) else p.as_uri()
        return f'<a href="{html.escape(href)}">{html.escape(text)}</a>'

    rows = []
    for c in summary["per_clip"]:
        status = c["status"]
        warn = "; ".join(c.get("warnings") or [])
        rows.append(
            f'<tr class="{html.escape(status.replace(" ", "-"))}"><td>{html.escape(c["clip"])}</td>'
            f"<td>{html.escape(status)}</td><td>{_num(c['frames'], 'd')}</td>"
            f"<td>{_pct(c['found_rate'])}</td><td>{_pct(c['rain_share'])}</td>"
            f"<td>{_num(c['fps'])}</td><td>{_num(c['seconds'])}</td>"
            f"<td>{link(c.get('report'), 'report')} {link(c.get('video_out'), 'video')}</td>"
            f'<td class="warn">{html.escape(warn)}</td></tr>'
        )
    failures = [c for c in summary["per_clip"] if c["status"] == "failed"]
    fail_html = ""
    if failures:
        items = "".join(
            f"<li><b>{html.escape(c['video'])}</b>: <code>{html.escape(c['error'] or '')}</code>"
            "</li>"
            for c in failures
        )
        fail_html = f"<h2>Failures ({len(failures)})</h2><ul>{items}</ul>"
    totals = (
        f"{summary['clips']} clips: {summary['done']} processed, {summary['skipped']} "
        f"complete from an earlier run, {summary.get('cut_short', 0)} cut short, "
        f"{summary['failed']} failed; {summary['frames']} "
        f"frames, both lanes found in {_pct(summary['found_rate'])}"
    )
    command = summary.get("command") or ""
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>clearlane fleet report</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222 }}
table {{ border-collapse: collapse; margin: 1em 0; width: 100% }}
th, td {{ border-bottom: 1px solid #ddd; padding: 4px 10px; text-align: left }}
td:nth-child(n+3):nth-child(-n+7) {{ text-align: right; font-variant-numeric: tabular-nums }}
tr.failed td {{ background: #fbeaea }}
tr.skipped td:nth-child(2) {{ color: #777 }}
td.warn {{ color: #9a6700; font-size: 0.85em }}
code {{ white-space: pre-wrap }}
</style></head><body>
<h1>clearlane fleet report</h1>
<p>{html.escape(totals)}</p>
{f"<p><code>{html.escape(command)}</code></p>" if command else ""}
<p>Per-frame rows: <a href="fleet.parquet">fleet.parquet</a>;
figures: <a href="fleet_summary.json">fleet_summary.json</a>.</p>
{fail_html}
<h2>Clips</h2>
<table><tr><th>clip</th><th>status</th><th>frames</th><th>lanes found</th>
<th>rainy (derain ran)</th><th>frames/s</th><th>seconds</th><th>outputs</th><th>warnings</th></tr>
{"".join(rows)}</table>
</body></html>
"""
    return write_text(path, page)
