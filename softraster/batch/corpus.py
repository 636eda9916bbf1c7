"""Rendering a corpus into a folder (resumable), and cross-checking a folder of images against it.

``render_corpus(manifest, "out/", executor)`` writes ``out/<id>.png`` (and, asked for,
``out/<id>.npz``: the bounds, so that the two files are a stored reference as the pytest
plugin writes them, :mod:`softraster.testing.baseline`) and ``out/index.json``::

    {"format": "softraster batch index 1", "softraster": "0.1.0", "manifest": "corpus.toml",
     "entries": [{"id": "fig2-top_320x180", "parameters": {"scene": "fig2-top", "size": [320, 180]},
                  "scene_sha256": "...", "softraster": "0.1.0", "renderer": "softraster numba",
                  "outputs": {"png": {"file": "fig2-top_320x180.png", "sha256": "..."}}}, ...]}

Every file is written atomically (a temporary file, then a rename), the index after the
files it records, so an interrupted run leaves only complete files and an index that
vouches for nothing it has not seen written. A later run **skips** an entry when its record
has the same parameters, scene hash (:func:`softraster.digest.scene_sha256`: an edited
scene file or mesh counts as a change) and softraster version, and every output it needs
is on disk with the recorded sha256; it renders the rest (missing, corrupted, stale).

``check_corpus(manifest, "gpu/", "report/", executor)`` cross-checks ``gpu/<id>.png`` for
every entry and writes ``report/summary.json`` and ``report/summary.html`` (worst first),
with a crosscheck report (``report/entries/<id>/index.html``) for each failing entry. Given
``corpus="out/"`` (rendered with bounds) it takes each entry's stored reference from there
instead of rendering it, where the reference is up to date.
"""

from __future__ import annotations

import hashlib
import html
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from ..digest import scene_sha256
from ..errors import PathError, SoftrasterError
from ..fileio import read_input, write_bytes_atomic
from .task import Options, check_entry, entry_scene, load_base, render_entry

INDEX = "index.json"
INDEX_FORMAT = "softraster batch index 1"
#: output kind -> file name suffix; ``<id>.png`` and ``<id>.npz`` make a stored reference
#: (:mod:`softraster.testing.baseline`)
SUFFIXES = {"png": ".png", "bounds": ".npz"}
#: the index is rewritten at most this often while a run goes on (and always at its end)
INDEX_EVERY_S = 1.0


def file_sha256(path: Path) -> str | None:
    """Hex sha256 of a file's bytes, or None if it cannot be read (or is no regular file)."""
    try:
        return hashlib.sha256(read_input(path, "output")).hexdigest()
    except (OSError, PathError):
        return None


def load_bases(manifest) -> dict:
    """``Entry.source -> Base`` for every entry; scene files are read (and checked) here."""
    bases = {}
    for entry in manifest.entries:
        if entry.source not in bases:
            bases[entry.source] = load_base(entry)
    return bases


def entry_scenes(manifest, bases: dict) -> dict:
    """id -> each entry's scene, built from its base (:func:`~softraster.batch.task.entry_scene`)."""
    return {e.id: entry_scene(bases[e.source].scene(), e) for e in manifest.entries}


def scene_digests(scenes: dict) -> dict:
    """id -> :func:`~softraster.digest.scene_sha256` of each scene of :func:`entry_scenes`."""
    memo: dict = {}  # each mesh hashed once, however many entries draw it
    return {i: scene_sha256(scene, memo) for i, scene in scenes.items()}


@dataclass
class RenderOutcome:
    """``rendered`` and ``skipped`` ids, ``failed`` id -> message, and the index written."""

    index: Path
    rendered: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)


def _read_index(path: Path, force: bool) -> dict:
    """id -> record of an existing index (empty if there is none, or ``force`` and it is unreadable)."""
    if not path.exists():
        return {}
    try:
        doc = json.loads(read_input(path, "batch index").decode("utf-8"))
        if doc.get("format") != INDEX_FORMAT:
            raise ValueError(f"format is {doc.get('format')!r}, not {INDEX_FORMAT!r}")
        return {r["id"]: r for r in doc["entries"]}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        if force:
            return {}
        raise ValueError(f"{path} is not a softraster batch index ({exc}); "
                         "give another folder, or --force to start this one afresh") from None


def _prepare_folder(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"-o {out}: exists and is not a folder")
    if out.is_dir():
        if not (out / INDEX).exists() and any(out.iterdir()) and not force:
            raise FileExistsError(f"{out} holds files but no {INDEX}, so it is not a batch folder; "
                                  "give a new or empty folder, or --force to write into it")
    else:
        out.mkdir(parents=True)


def _up_to_date(record: dict | None, parameters: dict, digest: str, options: Options, out: Path) -> bool:
    if not record or record.get("parameters") != parameters or record.get("scene_sha256") != digest:
        return False
    if record.get("softraster") != __version__:
        return False
    outputs = record.get("outputs", {})
    needed = ["png"] + (["bounds"] if options.bounds else [])
    if options.bounds and outputs.get("bounds", {}).get("subpixel_bits") != options.subpixel_bits:
        return False
    return all(kind in outputs and file_sha256(out / outputs[kind]["file"]) == outputs[kind]["sha256"] for kind in needed)


def _write_index(path: Path, manifest, records: dict) -> None:
    doc = {"format": INDEX_FORMAT, "softraster": __version__, "manifest": manifest.path.name,
           "entries": [records[e.id] for e in manifest.entries if e.id in records]}
    write_bytes_atomic(path, (json.dumps(doc, indent=1) + "\n").encode())


def render_corpus(manifest, out_dir, executor, options: Options | None = None, force: bool = False,
                  progress=None) -> RenderOutcome:
    """Render every entry of ``manifest`` that ``out_dir`` does not hold up to date.

    ``progress(n_to_render)`` makes an object with ``update(id, what)`` and ``close()``
    (:class:`~softraster.batch.progress.Progress`). Bad input (a scene file's error, a
    folder that is not a batch folder) raises before anything is rendered.
    """
    options = options or Options()
    out = Path(out_dir)
    bases = load_bases(manifest)  # scene files checked before the folder is touched
    digests = scene_digests(entry_scenes(manifest, bases))
    _prepare_folder(out, force)
    index = out / INDEX
    old = _read_index(index, force)
    outcome = RenderOutcome(index)
    records, todo = {}, []
    for entry in manifest.entries:
        if _up_to_date(old.get(entry.id), entry.to_dict(), digests[entry.id], options, out):
            records[entry.id] = old[entry.id]
            outcome.skipped.append(entry.id)
        else:
            todo.append(entry)
    bar = progress(len(todo)) if progress else None
    last_write = time.monotonic()
    try:
        for i, value in executor.run(render_entry, bases, [(e, options, digests[e.id]) for e in todo]):
            entry = todo[i]
            if isinstance(value, BaseException):
                outcome.failed[entry.id] = f"{type(value).__name__}: {value}"
                bar and bar.update(entry.id, f"FAILED: {outcome.failed[entry.id]}")
                continue
            outputs = {}
            for kind, data in value.files.items():
                name = entry.id + SUFFIXES[kind]
                write_bytes_atomic(out / name, data)
                outputs[kind] = {"file": name, "sha256": hashlib.sha256(data).hexdigest()}
            if "bounds" in outputs:
                outputs["bounds"]["subpixel_bits"] = options.subpixel_bits
            records[entry.id] = {"id": entry.id, "parameters": entry.to_dict(), "scene_sha256": digests[entry.id],
                                 "softraster": __version__, "renderer": value.renderer, "outputs": outputs}
            outcome.rendered.append(entry.id)
            bar and bar.update(entry.id, f"rendered ({value.seconds:.2f} s)")
            if time.monotonic() - last_write > INDEX_EVERY_S:
                _write_index(index, manifest, records)
                last_write = time.monotonic()
    finally:
        _write_index(index, manifest, records)  # also when interrupted: what was written is kept
        bar and bar.close()
    return outcome


# ---- cross-checking a folder of images ---------------------------------------------------

#: status -> rank in the summary (worst first); ``missing``, ``unreadable`` and ``error``
#: are bad input (exit 2), ``FAIL`` has unexplained pixels (exit 1)
STATUS_RANK = {"FAIL": 0, "missing": 1, "unreadable": 1, "error": 1, "ok": 2}


@dataclass
class CheckOutcome:
    """The summary's rows (worst first) and where it was written."""

    rows: list
    summary_json: Path
    summary_html: Path

    def exit_code(self) -> int:
        """2 if any image was missing or unreadable (or a check failed to run), else 1 if any
        pixel is unexplained, else 0."""
        statuses = {r["status"] for r in self.rows}
        if statuses & {"missing", "unreadable", "error"}:
            return 2
        return 1 if "FAIL" in statuses else 0


def _gpu_image(entry, scene, gpu_dir: Path):
    """``(png bytes, None)`` or ``(None, (status, message))`` for ``gpu_dir/<id>.png``.

    The file is read once, as a regular file, and its header checked as ``load_image``
    checks it (8 bits per channel, the pixel limit) and for the entry's size; the pixels are
    decoded where they are compared, on the worker (which reports data that do not decode)."""
    from ..compare import picture_size

    path = gpu_dir / f"{entry.id}.png"
    try:
        data = read_input(path, "image")
        width, height = picture_size(data, str(path))
    except FileNotFoundError:
        return None, ("missing", f"no image {path.name} in {gpu_dir}")
    except (OSError, SoftrasterError) as exc:
        return None, ("unreadable", str(exc))
    if (height, width) != (scene.height, scene.width):
        return None, ("unreadable", f"{path.name} is {width}x{height}, "
                                    f"the entry is {scene.width}x{scene.height}")
    return data, None


def _differing(counts: dict) -> int:
    return sum(v for k, v in counts.items() if k != "equal")


def _stored_reference(corpus: Path, entry, digest: str, subpixel_bits: int):
    """``(StoredReference or None, how)``: the entry's reference in a rendered corpus, if up to date."""
    from ..testing.baseline import current_baseline

    stored, stale = current_baseline(corpus / entry.id, scene_hash=digest, subpixel_bits=subpixel_bits)
    if stale is not None:
        return None, f"rendered (the stored one is stale: {stale})"
    if stored is None:
        return None, f"rendered (none stored in {corpus})"
    return stored, "stored"


def check_corpus(manifest, gpu_dir, report_dir, executor, options: Options | None = None,
                 progress=None, corpus=None) -> CheckOutcome:
    """Cross-check ``gpu_dir/<id>.png`` for every entry; write the summary into ``report_dir``.

    ``report_dir`` must not hold a summary yet (``FileExistsError``); the command line gives
    it a new folder and swaps that in when all is written. ``corpus``: a folder rendered by
    :func:`render_corpus` with bounds, whose up-to-date references are used instead of
    rendering them (each row's ``reference`` says which it was).
    """
    from ..crosscheck import write_report

    options = options or Options()
    gpu_dir, report_dir = Path(gpu_dir), Path(report_dir)
    if not gpu_dir.is_dir():
        raise FileNotFoundError(f"--against {gpu_dir}: no such folder")
    taken = [p for p in (report_dir / "summary.json", report_dir / "summary.html", report_dir / "entries") if p.exists()]
    if taken:
        raise FileExistsError(f"{taken[0]} exists: give check_corpus a new or empty folder")
    if corpus is not None and not Path(corpus).is_dir():
        raise FileNotFoundError(f"--corpus {corpus}: no such folder")
    bases = load_bases(manifest)
    scenes = entry_scenes(manifest, bases)
    digests = scene_digests(scenes) if corpus is not None else {}
    rows, tasks = {}, []
    for entry in manifest.entries:
        scene = scenes[entry.id]
        row = {"id": entry.id, "parameters": entry.to_dict(), "image": str(gpu_dir / f"{entry.id}.png")}
        data, problem = _gpu_image(entry, scene, gpu_dir)
        if problem:
            row.update(status=problem[0], message=problem[1])
        else:
            stored, row["reference"] = (None, "rendered") if corpus is None else \
                _stored_reference(Path(corpus), entry, digests[entry.id], options.subpixel_bits)
            tasks.append((entry, data, row["image"], options, stored))
        rows[entry.id] = row
    report_dir.mkdir(parents=True, exist_ok=True)
    bar = progress(len(tasks)) if progress else None
    try:
        for i, value in executor.run(check_entry, bases, tasks):
            row = rows[tasks[i][0].id]
            if isinstance(value, BaseException):
                row.update(status="error", message=f"{type(value).__name__}: {value}")
            elif value.unreadable:  # its pixels did not decode
                del row["reference"]
                row.update(status="unreadable", message=value.summary)
            else:
                row.update(status="ok" if value.ok else "FAIL", message=value.summary, counts=value.counts,
                           unexplained=value.counts["unexplained"], differing=_differing(value.counts),
                           loose_fraction=value.loose_fraction)
                if value.result is not None:
                    report = write_report(value.result, report_dir / "entries" / row["id"], overwrite=True)
                    row["report"] = report.relative_to(report_dir).as_posix()
            bar and bar.update(row["id"], row["status"])
    finally:
        bar and bar.close()
    for r in rows.values():
        r.setdefault("status", "error")  # no verdict came back
    ordered = sorted(rows.values(), key=lambda r: (STATUS_RANK[r["status"]], -r.get("unexplained", 0), -r.get("differing", 0)))
    outcome = CheckOutcome(ordered, report_dir / "summary.json", report_dir / "summary.html")
    counts = {s: sum(r["status"] == s for r in ordered) for s in STATUS_RANK}
    doc = {"softraster": __version__, "manifest": manifest.path.name, "against": str(gpu_dir),
           "subpixel_bits": options.subpixel_bits, "exit_status": outcome.exit_code(), "counts": counts,
           "entries": ordered}
    write_bytes_atomic(outcome.summary_json, (json.dumps(doc, indent=1) + "\n").encode())
    write_bytes_atomic(outcome.summary_html, _summary_html(doc).encode())
    return outcome


def _summary_html(doc: dict) -> str:
    def cell(r, key):
        return f"{r[key]:,}" if key in r else ""

    rows = "".join(
        f"<tr class={'bad' if r['status'] != 'ok' else 'ok'}><td>{html.escape(r['id'])}</td><td>{r['status']}</td>"
        f"<td>{cell(r, 'unexplained')}</td><td>{cell(r, 'differing')}</td>"
        f"<td>{'%.3f %%' % (100 * r['loose_fraction']) if 'loose_fraction' in r else ''}</td>"
        f"<td>{'<a href=%s>report</a>' % html.escape(r['report'], quote=True) if 'report' in r else ''}</td>"
        f"<td>{html.escape(r.get('message', ''))}</td><td>{html.escape(r.get('reference', ''))}</td></tr>"
        for r in doc["entries"]
    )
    totals = ", ".join(f"{n} {s}" for s, n in doc["counts"].items() if n)
    return f"""<!doctype html><html><head><meta charset=utf-8><title>softraster batch crosscheck</title>
<style>body{{font-family:sans-serif;margin:2em}} td,th{{padding:.2em .7em;text-align:left}} tr.bad td:nth-child(2){{color:#c00;font-weight:bold}}
tr.ok td:nth-child(2){{color:#080}}</style></head><body>
<h1>softraster batch crosscheck: {html.escape(doc['manifest'])} against {html.escape(doc['against'])}</h1>
<p>{len(doc['entries'])} entries: {totals}; sub-pixel bits {doc['subpixel_bits']}; exit status {doc['exit_status']}.
Worst first: unexplained pixels, then images that could not be checked, then the differing pixels of the rest.</p>
<table><tr><th>id</th><th>status</th><th>unexplained</th><th>differing pixels</th><th>admit &gt; &plusmn;1</th><th>report</th><th>summary</th><th>reference</th></tr>
{rows}</table></body></html>"""
