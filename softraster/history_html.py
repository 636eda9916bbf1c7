"""Pixel histories in the cross-check report (:func:`softraster.crosscheck.write_report`).

The page embeds the :func:`~softraster.explain.explain` history of a bounded set of
pixels: the unexplained ones first, then the other differing ones (edge, depth,
interpolation, then rounding), row by row, up to :data:`HISTORY_CAP`. It shows the first
few unexplained ones outright; clicking a pixel of the class map shows that pixel's
history, or, for a pixel the page holds none for, the ``softraster explain`` command that
gives it. Everything is in the page (JSON in a ``<script>`` element, a few lines of
JavaScript): no server, no network.
"""

from __future__ import annotations

import html
import json

import numpy as np

from .crosscheck import CLASSES, DEPTH_CLASS, EDGE_CLASS, INTERP_CLASS, ROUNDING, UNEXPLAINED
from .explain import explain_pixels

#: the most pixel histories a report embeds (about 1 kB and 10-15 ms each on figure 3)
HISTORY_CAP = 100
#: how many of the first unexplained pixels the page shows without a click
SHOWN = 3


def chosen_pixels(classes: np.ndarray, cap: int = HISTORY_CAP) -> list:
    """``[(x, y)]``: the unexplained pixels first, then the other classes from the most to
    the least telling (edge, depth, interpolation, rounding), row by row, at most ``cap``.

    ``classes`` : (H, W) uint8, :data:`softraster.crosscheck.CLASSES` indices.
    """
    out = []
    for cls in (UNEXPLAINED, EDGE_CLASS, DEPTH_CLASS, INTERP_CLASS, ROUNDING):
        ys, xs = np.nonzero(classes == cls)
        out += [(int(x), int(y)) for y, x in zip(ys[:cap - len(out)], xs[:cap - len(out)])]
    return out


def explain_command(scene_name: str, width: int, height: int, subpixel_bits: int) -> str:
    """The command line that prints the history of pixel ``X Y`` against the report's other.png."""
    bits = "" if subpixel_bits == 8 else f" --subpixel-bits {subpixel_bits}"
    return f"softraster explain {scene_name} X Y --width {width} --height {height}{bits} --against other.png"


def history_section(result, cap: int = HISTORY_CAP) -> str:
    """The report's pixel-history section (HTML with its data and script), or ``""`` where
    the result does not carry its scene (a :class:`~softraster.crosscheck.CrosscheckResult`
    made by hand)."""
    if result.scene is None:
        return ""
    pixels = chosen_pixels(result.classes, cap)
    histories = explain_pixels(result.scene, pixels, against=result.other, against_name="other.png",
                               subpixel_bits=result.tolerance.subpixel_bits, tolerance=result.tolerance)
    h, w = result.classes.shape
    data = {
        "command": explain_command(result.scene_name, w, h, result.tolerance.subpixel_bits),
        "held": len(pixels),
        "pixels": {f"{p.x},{p.y}": {"class": CLASSES[result.classes[p.y, p.x]], "text": p.format_text()}
                   for p in histories},
    }
    first = [p for p in histories if result.classes[p.y, p.x] == UNEXPLAINED][:SHOWN]
    shown = "".join(f"<pre class=history>{html.escape(p.format_text())}</pre>" for p in first)
    # "</" would end the script element early; JSON allows the escaped form
    payload = json.dumps(data).replace("</", "<\\/")
    return f"""
<style>.history{{background:#fff;border:1px solid #ccc;padding:.6em;overflow:auto;max-height:40em;white-space:pre-wrap}}
#pixel-history{{position:sticky;bottom:0;max-height:40vh;box-shadow:0 -2px 6px #0002}}</style>
<h2>Pixel history</h2>
<p>Click a pixel of the class map to see what the reference did there: every triangle that reached
the pixel centre, the depth test, the bounds and why this image's value is or is not admissible.
The page holds the history of {len(pixels):,} pixels (unexplained first, then the other differing ones).</p>
<pre id=pixel-history class=history>Click a pixel of the class map (this panel stays in view at the bottom of the window).</pre>
{'<h3>The first unexplained pixels</h3>' + shown if shown else ''}
<script type=application/json id=history-data>{payload}</script>
<script>{_SCRIPT}</script>"""


_SCRIPT = """
(function () {
  const data = JSON.parse(document.getElementById('history-data').textContent);
  const panel = document.getElementById('pixel-history');
  const map = document.querySelector("img[src='classes.png']");
  function show(x, y) {
    const h = data.pixels[x + ',' + y];
    panel.textContent = h ? h.text : 'pixel (' + x + ', ' + y + '): this page holds no history for it ('
      + 'it holds ' + data.held + ' pixels, unexplained first). Run:\\n  '
      + data.command.replace('X Y', x + ' ' + y);
  }
  map.style.cursor = 'crosshair';
  map.addEventListener('click', function (e) {
    e.preventDefault();  // the image is also a link to the full-size picture
    const r = map.getBoundingClientRect();
    const fx = (e.clientX - r.left - map.clientLeft) * map.naturalWidth / map.clientWidth;
    const fy = (e.clientY - r.top - map.clientTop) * map.naturalHeight / map.clientHeight;
    const x = Math.min(map.naturalWidth - 1, Math.max(0, Math.floor(fx)));
    const y = Math.min(map.naturalHeight - 1, Math.max(0, Math.floor(fy)));
    show(x, y);
    history.replaceState(null, '', '#' + x + ',' + y);
  });
  const m = /^#(\\d+),(\\d+)$/.exec(location.hash);  // a link to one pixel's history
  if (m) show(+m[1], +m[2]);
})();
"""
