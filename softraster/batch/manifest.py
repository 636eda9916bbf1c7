'''Batch manifests: a corpus of scenes crossed with sweeps, one entry per image.

``load_manifest("corpus.toml") -> Manifest``. A manifest is one or more ``[[sweep]]``
tables; each crosses its ``scenes`` with every value of each swept key::

    [[sweep]]
    scenes = ["fig2-default", "fig3", "../scenes/cylinder-and-armadillo.toml"]
    phi_degrees = [0, 90, 180, 270]   # orbit angles, or phi = [...] in radians
    theta_degrees = 20                # a single value needs no list
    radius = [3, 6]                   # orbit radius
    size = ["1280x720", [320, 180]]   # "WxH" or [W, H]
    shading = ["lit", "normals"]      # override every draw's shader
    mode = ["indexed", "soup"]        # glDrawElements or the course loader's soup

    [[sweep]]                         # more sweeps add more entries
    scenes = ["fig4-roll"]

The rules
---------
* ``scenes`` names figure views (``fig2-top``; ``softraster scenes`` lists them), figure
  sheets (``fig3``: each of its views) or ``.toml`` scene files, relative to the manifest's
  folder.
* A key left out keeps the scene's own value (a figure's camera, a scene file's
  ``[scene] width``, its meshes' ``indexed``). The orbit keys replace only the angle or
  radius they name and need a scene with an orbit camera (not ``matrix``).
* Entries come in manifest order: sweep by sweep, scene by scene, then ``phi``, ``theta``,
  ``radius``, ``size``, ``shading``, ``mode`` (the last varies fastest).
* Each entry has an **id**, its file name in the output folder: the scene's name (a scene
  file's stem) and then each parameter the sweep sets, in that order, joined by ``_``:
  ``fig3-lit-front_phi90_theta20_r3_320x180_normals_soup``. Angles in degrees print as
  written (``phi22.5``), in radians with a suffix (``phi0.8rad``); numbers use the shortest
  form that reads back exactly. So an id depends only on the entry's parameters, never on
  its position, and adding a sweep value adds entries without renaming the others. Two
  entries with one id (the same scene twice, two scene files of one stem) are an error.

Every mistake raises :class:`~softraster.errors.SceneError` naming the file, line, table
and key, as scene files' errors do::

    corpus.toml:3: [[sweep]] #1: phi_degrees[1]: expected a finite number, got 'x' (a string)
'''

from __future__ import annotations

import difflib
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..figures import FIGURES, MODES, SHEETS
from ..scene import MAX_SIDE, SHADINGS, degrees_hint
# the scene files' error machinery: messages with file, line, table and key
from ..scenefile import (_angle_key, _check_keys, _describe, _integer, _number, _parse_toml, _read_toml_text, _Source,
                         _string, _Where)

SWEEP_KEYS = ("scenes", "phi", "phi_degrees", "theta", "theta_degrees", "radius", "size", "shading", "mode")
#: the swept parameters in id order (angles in one unit or the other)
PARAMETERS = ("phi", "theta", "radius", "size", "shading", "mode")
MAX_ENTRIES = 1_000_000
_SAFE = re.compile(r"[^A-Za-z0-9.+-]+")


@dataclass(frozen=True)
class Entry:
    """One image of the corpus.

    id : str -- stable, readable, unique in the manifest (the output's file name)
    scene : str -- the figure view, or the scene file as the manifest writes it
    path : Path or None -- the scene file, resolved (None for a figure)
    parameters : dict -- what the sweep sets, JSON-ready: ``phi_degrees`` / ``phi`` (radians),
        ``theta_degrees`` / ``theta``, ``radius``, ``size`` ([W, H]), ``shading``, ``mode``
    """

    id: str
    scene: str
    path: Path | None = None
    parameters: dict = field(default_factory=dict)

    @property
    def source(self) -> tuple:
        """What the base scene depends on: ``(scene, width, height, mode)`` (None = the scene's own)."""
        w, h = self.parameters.get("size", (None, None))
        return (self.scene, w, h, self.parameters.get("mode"))

    def to_dict(self) -> dict:
        return {"scene": self.scene, **{k: list(v) if k == "size" else v for k, v in self.parameters.items()}}


@dataclass
class Manifest:
    """The expanded corpus: ``entries`` in manifest order, read from ``path``."""

    path: Path
    entries: list


def _number_text(x: float) -> str:
    """Shortest text that reads back as ``x``: 45.0 -> '45', 0.1 -> '0.1'."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def _id_part(key: str, value) -> str:
    if key in ("phi", "theta", "phi_degrees", "theta_degrees"):
        name, degrees = key.split("_")[0], key.endswith("_degrees")
        return f"{name}{_number_text(value)}{'' if degrees else 'rad'}"
    if key == "radius":
        return f"r{_number_text(value)}"
    if key == "size":
        return f"{value[0]}x{value[1]}"
    return value  # shading, mode


def _values(where: _Where, t: dict, key: str, parse) -> list:
    """The swept values of ``key``: a list, or one value standing for a list of one."""
    v = t[key]
    items = v if isinstance(v, list) and not (key == "size" and _is_size_pair(v)) else [v]
    if not items:
        raise where.error((key,), "an empty list gives no entries; leave the key out to keep the scene's own value")
    return [parse((key, i) if isinstance(v, list) and items is v else (key,), x) for i, x in enumerate(items)]


def _is_size_pair(v) -> bool:
    return len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)


def _size(where: _Where, keys, v) -> tuple[int, int]:
    if isinstance(v, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", v)
        if not m:
            raise where.error(keys, f"expected \"WxH\" such as \"1280x720\" or [W, H], got {_describe(v)}")
        w, h = int(m.group(1)), int(m.group(2))
    elif isinstance(v, list) and len(v) == 2:
        w, h = v
    else:
        raise where.error(keys, f"expected \"WxH\" such as \"1280x720\" or [W, H], got {_describe(v)}")
    return (_integer(where, keys, w, 1, MAX_SIDE), _integer(where, keys, h, 1, MAX_SIDE))


def _angle(where: _Where, keys, v, key: str) -> float:
    """An orbit angle; in radians (``phi``, ``theta``) one beyond a full turn is surely degrees."""
    x = _number(where, keys, v)
    hint = None if key.endswith("_degrees") else degrees_hint(key, x)
    if hint:
        raise where.error(keys, f"{hint}; for {v} degrees write {key}_degrees")
    return x


def _scenes(where: _Where, t: dict, base: Path) -> list[tuple[str, Path | None]]:
    """``[(name, path or None)]``: figure views (sheets expanded) and scene files."""
    if "scenes" not in t:
        raise where.error((), "missing key 'scenes' (figure views, figure sheets or .toml scene files)")
    v = t["scenes"]
    items = v if isinstance(v, list) else [v]
    if not items:
        raise where.error(("scenes",), "an empty list gives no entries")
    out = []
    for i, name in enumerate(items):
        keys = ("scenes", i) if isinstance(v, list) else ("scenes",)
        name = _string(where, keys, name)
        if name in FIGURES:
            out.append((name, None))
        elif name in SHEETS:
            out.extend((view, None) for row in SHEETS[name] for view in row)
        elif name.lower().endswith(".toml"):
            path = Path(name).expanduser()
            path = path if path.is_absolute() else base / path
            if not path.is_file():
                raise where.error(keys, f"scene file not found: {path}")
            out.append((name, path))
        else:
            close = difflib.get_close_matches(name, [*FIGURES, *SHEETS], n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else "; 'softraster scenes' lists the figures"
            raise where.error(keys, f"unknown scene {name!r}: not a figure view, a figure sheet or a .toml file{hint}")
    return out


def _sweep(where: _Where, t: dict, base: Path) -> list[Entry]:
    _check_keys(where, t, SWEEP_KEYS)
    scenes = _scenes(where, t, base)
    axes = []  # [(parameter key as recorded, [values])], in id order
    for name in PARAMETERS:
        if name in ("phi", "theta"):
            key = _angle_key(where, t, name)
            if key is not None:
                axes.append((key, _values(where, t, key, lambda k, x, key=key: _angle(where, k, x, key))))
        elif name in t:
            parse = {
                "radius": lambda k, x: _number(where, k, x, positive=True),
                "size": lambda k, x: _size(where, k, x),
                "shading": lambda k, x: _string(where, k, x, SHADINGS),
                "mode": lambda k, x: _string(where, k, x, MODES),
            }[name]
            axes.append((name, _values(where, t, name, parse)))
    count = len(scenes)
    for _, values in axes:
        count *= len(values)
    if count > MAX_ENTRIES:
        raise where.error((), f"this sweep makes {count:,} entries, more than {MAX_ENTRIES:,}")
    entries = []
    for scene, path in scenes:
        stem = _SAFE.sub("-", path.stem if path else scene).strip("-") or "scene"
        for combo in itertools.product(*(values for _, values in axes)):
            parameters = {key: value for (key, _), value in zip(axes, combo)}
            parts = [stem] + [_id_part(key, value) for key, value in parameters.items()]
            entries.append(Entry("_".join(parts), scene, path, parameters))
    return entries


def parse_manifest(text: str, base_dir=".", name: str = "<manifest>") -> Manifest:
    """:func:`load_manifest` on TOML ``text``; scene files are relative to ``base_dir``."""
    doc = _parse_toml(text, name)
    src = _Source(text)
    top = _Where(name, src, None)
    stray = [k for k in doc if k in SWEEP_KEYS]
    if stray:
        raise top.error((stray[0],), f"'{stray[0]}' belongs in a [[sweep]] table", show=(stray[0],))
    _check_keys(top, doc, ("sweep",))
    sweeps = doc.get("sweep")
    if isinstance(sweeps, dict):
        raise top.error(("sweep",), "write [[sweep]] (an array of tables), not [sweep]")
    if not sweeps:
        raise top.error((), "no [[sweep]] table: a manifest needs at least one, with 'scenes = [...]'")
    base = Path(base_dir)
    entries, first_seen = [], {}
    for i, t in enumerate(sweeps):
        where = _Where(name, src, "sweep", i)
        for entry in _sweep(where, t, base):
            if entry.id in first_seen:
                j = first_seen[entry.id]
                other = "this [[sweep]]" if j == i else f"[[sweep]] #{j + 1}"
                raise where.error(("scenes",), f"entry id {entry.id!r} is made twice (also by {other}): "
                                  "list each scene once, and give scene files distinct names")
            first_seen[entry.id] = i
            entries.append(entry)
        if len(entries) > MAX_ENTRIES:
            raise where.error((), f"the manifest makes more than {MAX_ENTRIES:,} entries")
    return Manifest(Path(name), entries)


def load_manifest(path) -> Manifest:
    """Read and expand a batch manifest (the schema is in this module's docstring).

    Raises ``SceneError`` naming file, line, table and key for any mistake in it (scene
    files are checked for existence here, and for their content when the batch loads
    them); ``FileNotFoundError`` if ``path`` does not exist.
    """
    path = Path(path)
    manifest = parse_manifest(_read_toml_text(path, "manifest"), path.parent, str(path))
    manifest.path = path
    return manifest
