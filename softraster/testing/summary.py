"""The session's summary: every image check on one page (``summary.html``) and as data (``summary.json``).

The page lists the checks failed first, each with its status, where its reference came
from, the pixel counts per class, a thumbnail of the image under test (and of the class map
where it failed) and a link to its report; the totals come first. Links are relative, so
the results folder can be moved or archived by CI as it is.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from ..crosscheck import CLASSES
from ..fileio import write_bytes_atomic

FORMATS = ("html", "json")


def parse_formats(text: str) -> tuple[str, ...]:
    """``"html,json"`` -> ``("html", "json")``; raises ``ValueError`` naming an unknown one."""
    formats = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"--softraster-summary={text}: expected html, json or html,json, got {', '.join(bad) or 'nothing'}")
    return formats


def totals(records) -> dict:
    """Checks per status and per reference source."""
    out = {"checks": len(records), "passed": 0, "failed": 0}
    for r in records:
        out[r.status] += 1
        out[f"reference_{r.reference}"] = out.get(f"reference_{r.reference}", 0) + 1
    return out


def write_summary(records, folder: Path, formats) -> list[Path]:
    """Write ``summary.html`` and/or ``summary.json`` into ``folder``; return the paths."""
    from .. import __version__

    ordered = sorted(records, key=lambda r: (r.status != "failed", r.test, r.name or ""))
    written = []
    if "json" in formats:
        data = {"softraster_version": __version__, "totals": totals(records), "checks": [r.to_dict() for r in ordered]}
        write_bytes_atomic(folder / "summary.json", json.dumps(data, indent=2).encode())
        written.append(folder / "summary.json")
    if "html" in formats:
        write_bytes_atomic(folder / "summary.html", _page(ordered, totals(records), __version__).encode())
        written.append(folder / "summary.html")
    return written


def _img(src: str | None, alt: str) -> str:
    return f"<a href='{html.escape(src)}'><img src='{html.escape(src)}' alt='{alt}'></a>" if src else ""


def _row(r) -> str:
    e = html.escape
    counts = "".join(f"<td class=n>{r.counts[c]:,}</td>" for c in CLASSES)
    test = e(r.test) + (f" <b>[{e(r.name)}]</b>" if r.name else "")
    ref = e(r.reference) + (f"<div class=note>{e(r.note)}</div>" if r.note else "")
    report = f"<a href='{e(r.report)}'>report</a>" if r.report else ""
    cause = "".join(f"<div class=note>{e(line)}</div>" for line in r.diagnosis or ())
    return (f"<tr class={r.status}><td>{test}{cause}</td><td>{e(r.scene)} ({r.width}x{r.height})</td>"
            f"<td class=status>{r.status}</td><td>{ref}</td>{counts}<td class=n>{r.seconds:.2f} s</td>"
            f"<td class=pics>{_img(r.thumbnail, 'image')}{_img(r.classes_thumbnail, 'classes')}</td><td>{report}</td></tr>")


def _page(records, t: dict, version: str) -> str:
    heads = "".join(f"<th>{c}</th>" for c in CLASSES)
    sources = ", ".join(f"{v} {k.removeprefix('reference_')}" for k, v in t.items() if k.startswith("reference_"))
    verdict = "fail" if t["failed"] else "ok"
    return f"""<!doctype html><html><head><meta charset=utf-8><title>softraster image checks</title>
<style>body{{font-family:sans-serif;margin:2em;background:#fafafa}} table{{border-collapse:collapse}}
td,th{{padding:.3em .6em;border-bottom:1px solid #ddd;vertical-align:top;text-align:left}} td.n{{text-align:right;white-space:nowrap}} td.pics{{white-space:nowrap}}
tr.failed .status,.fail{{color:#c00;font-weight:bold}} tr.passed .status,.ok{{color:#080}} .note{{color:#666;font-size:90%}}
img{{max-height:90px;image-rendering:pixelated;border:1px solid #ccc;margin-right:.3em}}</style></head><body>
<h1>softraster image checks: <span class={verdict}>{t['failed']} failed</span> of {t['checks']}</h1>
<p>{t['passed']} passed, {t['failed']} failed; references: {sources or 'none'}; softraster {html.escape(version)}.
A check fails where a pixel lies outside every value a correct implementation could produce (<b>unexplained</b>).</p>
<table><tr><th>test</th><th>scene</th><th>status</th><th>reference</th>{heads}<th>time</th><th>image, classes</th><th></th></tr>
{''.join(_row(r) for r in records)}</table></body></html>"""
