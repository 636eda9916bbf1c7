"""Bad input of every kind: a named error, in time and memory bounded by the input, nothing lost.

One test (or a few) per class of issue 12: header counts, nesting, special files, racing and
interrupted writes, image depth and size, mesh and cylinder limits, error classes, warnings,
and the CLI's one-line error for each.
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import warnings
import zlib
from pathlib import Path

import numpy as np
import plyfile
import pytest
from numpy.testing import assert_array_equal
from PIL import Image

import softraster as sr
from softraster.cli import main
from softraster.batch.task import decode_png
from softraster.compare import load_image
from softraster.diagnose import load_image_with_facts
from softraster.errors import ImageFormatError, LimitError, MeshFormatError, PathError, SceneError
from softraster.fileio import atomic_output, atomic_outputs
from softraster.formats.comp3811bin import MAGIC, load_comp3811bin, save_comp3811bin
from softraster.formats.ply import read_ply
from softraster.images import save_png
from softraster.mesh import MAX_CYLINDER_SUBDIVS, MAX_TRIANGLES, MAX_VERTICES, make_cylinder
from softraster.scene import MAX_PIXELS
from softraster.scenefile import load_scene_file, parse_scene

SMALL = ["--width", "16", "--height", "9"]


@contextlib.contextmanager
def deadline(seconds: int):
    """Fail (instead of hanging the suite) if the block has not finished after ``seconds``.

    Not a timing assertion: the bound is hundreds of times what the block needs; it turns a
    regression to 'blocks forever' or 'quadratic' into a failure."""

    def expired(signum, frame):
        raise AssertionError(f"did not finish within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def png_bytes(width: int, height: int, depth: int, color_type: int, rows: bytes) -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, depth, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows, 9)) + chunk(b"IEND", b"")


def ply_header(vertices: int, faces: int, fmt: str = "binary_little_endian") -> bytes:
    return (f"ply\nformat {fmt} 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n").encode()  # fmt: skip


def sparse(path: Path, head: bytes, size: int) -> Path:
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)  # a hole: no disk, no memory, but the size the header claims
    return path


# ---- PLY header counts -------------------------------------------------------------------


@pytest.mark.parametrize("count", [b"-1", b"+3", b"0x10", b"1e3", b"", b"3 4"])
def test_ply_counts_that_are_not_whole_numbers_are_refused_before_plyfile(tmp_path, monkeypatch, count):
    path = tmp_path / "m.ply"
    path.write_bytes(ply_header(3, 1).replace(b"element face 1", b"element face " + count) + bytes(36 + 13))
    monkeypatch.setattr(plyfile.PlyData, "read", lambda *a, **k: pytest.fail("plyfile saw the header"))
    with pytest.raises(MeshFormatError, match="expected 'element NAME COUNT' with COUNT a whole number"):
        read_ply(path)


def test_ascii_ply_of_many_empty_faces_is_refused_from_its_size(tmp_path, monkeypatch):
    # 100,000 faces of 0 vertices in 200 kB: a triangle needs "3 a b c\n", so not even read
    path = tmp_path / "empty-faces.ply"
    path.write_bytes(ply_header(3, 100_000, "ascii") + b"0 0 0\n" * 3 + b"0\n" * 100_000)
    monkeypatch.setattr(plyfile.PlyData, "read", lambda *a, **k: pytest.fail("plyfile read the faces"))
    with pytest.raises(MeshFormatError, match=r"face': the header claims 100000 rows, which need at least 800000 bytes \(a face holds at least 3"):
        read_ply(path)


def test_binary_triangles_are_read_without_a_loop_over_rows(tmp_path, monkeypatch):
    faces = np.array([[0, 1, 2], [2, 1, 0], [0, 2, 1]], np.int32)
    rows = b"".join(b"\x03" + f.astype("<i4").tobytes() for f in faces)
    path = tmp_path / "tri.ply"
    path.write_bytes(ply_header(3, 3) + np.eye(3, dtype="<f4").tobytes() + rows)
    # plyfile's row-by-row reader would take minutes for tens of millions of faces
    monkeypatch.setattr(plyfile.PlyElement, "_read_bin", lambda *a, **k: pytest.fail("read row by row"))
    mesh = read_ply(path)
    assert_array_equal(mesh.triangles, faces)
    assert_array_equal(mesh.positions, np.eye(3))


def test_binary_quads_are_read_without_a_loop_over_rows(tmp_path, monkeypatch):
    rows = b"\x04" + struct.pack("<4i", 0, 1, 2, 3) + b"\x04" + struct.pack("<4i", 3, 2, 1, 0)
    path = tmp_path / "quads.ply"
    path.write_bytes(ply_header(4, 2) + np.zeros((4, 3), "<f4").tobytes() + rows)
    monkeypatch.setattr(plyfile.PlyElement, "_read_bin", lambda *a, **k: pytest.fail("read row by row"))
    assert_array_equal(read_ply(path).triangles, [[0, 1, 2], [0, 2, 3], [3, 2, 1], [3, 1, 0]])


def test_binary_polygons_of_mixed_sizes_still_read(tmp_path):
    rows = b"\x03" + struct.pack("<3i", 0, 1, 2) + b"\x04" + struct.pack("<4i", 0, 1, 2, 3)
    path = tmp_path / "mixed.ply"
    path.write_bytes(ply_header(4, 2) + np.zeros((4, 3), "<f4").tobytes() + rows)
    assert_array_equal(read_ply(path).triangles, [[0, 1, 2], [0, 1, 2], [0, 2, 3]])


def test_sparse_ply_with_more_faces_than_the_limit_is_refused_before_reading(tmp_path, monkeypatch):
    faces = MAX_TRIANGLES + 1
    head = ply_header(3, faces)
    path = sparse(tmp_path / "huge.ply", head, len(head) + 36 + 13 * faces)  # 436 MB, all a hole
    monkeypatch.setattr(plyfile.PlyData, "read", lambda *a, **k: pytest.fail("plyfile read it"))
    with pytest.raises(LimitError, match=f"{faces:,} faces, more than the {MAX_TRIANGLES:,}"):
        read_ply(path)


# ---- a valid but huge mesh ---------------------------------------------------------------


def test_comp3811bin_as_large_as_its_counts_but_over_the_limit_is_refused(tmp_path):
    v = MAX_VERTICES + 1
    path = sparse(tmp_path / "huge.comp3811bin", MAGIC + struct.pack("<II", v, 0), 24 + 36 * v)  # 1.2 GB hole
    with pytest.raises(LimitError, match=f"{v:,} vertices, more than the {MAX_VERTICES:,}"):
        load_comp3811bin(path)


def test_cylinder_subdivisions_have_a_limit(tmp_path):
    assert make_cylinder(True, MAX_CYLINDER_SUBDIVS // 256).vertex_count == 12 * MAX_CYLINDER_SUBDIVS // 256
    with pytest.raises(LimitError, match=f"subdivs = 1,048,576 is more than the {MAX_CYLINDER_SUBDIVS:,}"):
        make_cylinder(True, 1 << 20)
    with pytest.raises(SceneError, match=rf":4: .*cylinder.subdivs: expected an integer in 3..{MAX_CYLINDER_SUBDIVS}, got 1048576"):
        parse_scene('[[mesh]]\nname = "c"\n[mesh.cylinder]\nsubdivs = 1048576\n')


def test_a_scene_of_more_triangles_than_the_depth_key_numbers_is_a_limit_error():
    class Claims(sr.SimpleMeshData):  # a mesh that says it has 2**39 triangles, without holding them
        triangle_count = 1 << 39

    mesh = Claims(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    sr.Scene([sr.Draw(mesh)])  # 2**39 is fine
    with pytest.raises(LimitError, match="1,099,511,627,776 triangles in all draws, more than the 1,099,511,627,775"):
        sr.Scene([sr.Draw(mesh), sr.Draw(mesh)])


# ---- scene files -------------------------------------------------------------------------


@pytest.mark.parametrize("text", ["a = " + "[" * 5000, "a = " + "{b = " * 5000, "[" * 5000])
def test_deeply_nested_toml_is_a_scene_error(text):
    with pytest.raises(SceneError, match="<scene>"):
        parse_scene(text)


def test_a_home_folder_of_an_unknown_user_is_a_scene_error():
    with pytest.raises(SceneError, match=r":3: \[\[mesh\]\] #1 'm': path: '~nosuchuser[a-z]*/m.ply': cannot expand '~'"):
        parse_scene('[[mesh]]\nname = "m"\npath = "~nosuchuserxyzzy/m.ply"\n')


def test_nul_and_overlong_mesh_paths_are_scene_errors():
    with pytest.raises(SceneError, match=r":3: .*path: the path .* contains a NUL byte"):
        parse_scene('[[mesh]]\nname = "m"\npath = "a\\u0000b.ply"\n')
    with pytest.raises(SceneError, match=r":3: .*path: the name .* longer than the 255"):
        parse_scene(f'[[mesh]]\nname = "m"\npath = "{"x" * 300}.ply"\n')


def test_the_line_finder_is_linear_in_the_line_length():
    # "[a" then a million spaces: the old header pattern backtracked over every split (hours)
    text = "[a" + " " * 1_000_000 + "\n[scene]\nwidht = 3\n"
    with deadline(20), pytest.raises(SceneError):
        parse_scene(text)
    with deadline(20), pytest.raises(SceneError, match=r"<scene>:3: \[scene\]: unknown key 'widht'"):
        parse_scene("[scene]" + " " * 1_000_000 + "\n\nwidht = 3\n")


# ---- special files as inputs -------------------------------------------------------------


@pytest.fixture
def fifo(tmp_path):
    def make(name):
        path = tmp_path / name
        os.mkfifo(path)
        return path

    return make


def test_fifos_are_refused_not_read(fifo, tmp_path):
    with deadline(20):
        with pytest.raises(PathError, match=r"scene\.toml is a FIFO \(named pipe\), not a regular file"):
            load_scene_file(fifo("scene.toml"))
        with pytest.raises(PathError, match=r"m\.ply is a FIFO"):
            read_ply(fifo("m.ply"))
        with pytest.raises(PathError, match=r"m\.comp3811bin is a FIFO"):
            load_comp3811bin(fifo("m.comp3811bin"))
        with pytest.raises(PathError, match=r"a\.png is a FIFO"):
            load_image(fifo("a.png"))
        with pytest.raises(PathError, match="is a folder, not a regular file"):
            load_comp3811bin(tmp_path)
        fifo("mesh.ply")
        scene = tmp_path / "s.toml"
        scene.write_text('[[mesh]]\nname = "m"\npath = "mesh.ply"\n')
        with pytest.raises(SceneError, match=r":3: .*path: cannot load .*mesh\.ply is a FIFO"):
            load_scene_file(scene)


def test_cli_refuses_a_fifo_in_one_line(fifo, tmp_path, capsys):
    with deadline(20):
        assert main(["render", str(fifo("s.toml")), "-o", str(tmp_path / "o.png")]) == 2
        assert main(["convert", str(fifo("m.ply")), str(tmp_path / "o.comp3811bin")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all("FIFO (named pipe), not a regular file" in line for line in err)


def _cli(*args, cwd) -> subprocess.CompletedProcess:
    """``softraster ARGS`` in a child process, killed (and the test failed) after 60 s."""
    return subprocess.run([sys.executable, "-m", "softraster", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60)


def _sixteen_bit_rgb(path: Path) -> Path:
    path.write_bytes(png_bytes(96, 54, 16, 2, (b"\0" + bytes(96 * 6)) * 54))
    return path


def test_crosscheck_refuses_a_fifo_or_a_16_bit_png_in_one_line(fifo, tmp_path):
    for image, why in ((fifo("gpu.png"), "gpu.png is a FIFO (named pipe), not a regular file"),
                       (_sixteen_bit_rgb(tmp_path / "deep.png"), "deep.png: a 16-bit RGB PNG is not 8 bits per channel")):
        run = _cli("crosscheck", "fig2-top", "--against", str(image), "--width", "96", "--height", "54", cwd=tmp_path)
        assert run.returncode == 2 and run.stdout == "" and len(run.stderr.splitlines()) == 1
        assert run.stderr.startswith("softraster crosscheck: error: ") and why in run.stderr
    with deadline(20), pytest.raises(PathError, match="gpu.png is a FIFO"):
        load_image_with_facts(tmp_path / "gpu.png")  # the diagnosis's reader: checked as load_image is
    with pytest.raises(ImageFormatError, match="deep.png: a 16-bit RGB PNG"):
        load_image_with_facts(tmp_path / "deep.png")


def test_batch_against_a_folder_with_a_fifo_and_a_16_bit_png_says_so_per_entry(fifo, tmp_path):
    (tmp_path / "c.toml").write_text('[[sweep]]\nscenes = ["fig2-top"]\nphi_degrees = [0, 45]\nsize = "96x54"\n')
    (tmp_path / "gpu").mkdir()
    fifo("gpu/fig2-top_phi0_96x54.png")
    _sixteen_bit_rgb(tmp_path / "gpu" / "fig2-top_phi45_96x54.png")
    run = _cli("batch", "c.toml", "--against", "gpu", "--backend", "numpy", "--workers", "1", "--report", "r", cwd=tmp_path)
    assert run.returncode == 2
    rows = [line for line in run.stdout.splitlines() if ": unreadable: " in line]
    assert rows == ["fig2-top_phi0_96x54: unreadable: image: gpu/fig2-top_phi0_96x54.png is a FIFO (named pipe), "
                    "not a regular file",
                    "fig2-top_phi45_96x54: unreadable: gpu/fig2-top_phi45_96x54.png: a 16-bit RGB PNG is not 8 bits "
                    "per channel; save it as an 8-bit RGB, RGBA, grayscale or palette PNG"]
    assert "Traceback" not in run.stderr
    # a worker decodes the bytes the client read with the same checks
    with pytest.raises(ImageFormatError, match="x.png: a 16-bit RGB PNG"):
        decode_png((tmp_path / "gpu" / "fig2-top_phi45_96x54.png").read_bytes(), "x.png")


def test_batch_into_a_folder_whose_index_is_a_fifo_refuses_it(fifo, tmp_path):
    (tmp_path / "c.toml").write_text('[[sweep]]\nscenes = ["fig2-top"]\nsize = "96x54"\n')
    (tmp_path / "out").mkdir()
    fifo("out/index.json")
    run = _cli("batch", "c.toml", "-o", "out", "--backend", "numpy", "--workers", "1", cwd=tmp_path)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.splitlines()[1:] == ["softraster batch: error: out/index.json is not a softraster batch index (batch "
                                       "index: out/index.json is a FIFO (named pipe), not a regular file); give "
                                       "another folder, or --force to start this one afresh"]


@pytest.mark.parametrize("bad", ["a\0b", "x" * 300])
def test_unusable_paths_are_path_errors_everywhere(tmp_path, bad):
    path = str(tmp_path / f"{bad}.png")
    for load in (load_image, read_ply, load_comp3811bin, load_scene_file):
        with pytest.raises(PathError, match="NUL byte|longer than the 255"):
            load(path)
    with pytest.raises(PathError, match="NUL byte|longer than the 255"):
        save_png(path, np.zeros((1, 1, 3), np.uint8))


# ---- outputs: create without replacing, interrupts, several at once ----------------------


def test_a_target_created_during_the_write_is_not_replaced(tmp_path):
    out = tmp_path / "out.png"
    with pytest.raises(FileExistsError, match="out.png exists"):
        with atomic_output(out, overwrite=False) as tmp:
            tmp.write_bytes(b"mine")
            out.write_bytes(b"theirs")  # the other run won the race
    assert out.read_bytes() == b"theirs" and files(tmp_path) == ["out.png"]


def test_two_racing_writers_exactly_one_wins(tmp_path):
    out, barrier, results = tmp_path / "out.bin", threading.Barrier(2), []

    def write(data):
        try:
            with atomic_output(out, overwrite=False) as tmp:
                tmp.write_bytes(data)
                barrier.wait()  # both have passed the "exists?" check before either commits
            results.append(data)
        except FileExistsError:
            results.append(None)

    threads = [threading.Thread(target=write, args=(d,)) for d in (b"first", b"second")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [r for r in results if r is not None]
    assert len(winners) == 1 and out.read_bytes() == winners[0] and files(tmp_path) == ["out.bin"]


def test_several_outputs_appear_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.json"
    with pytest.raises(FileExistsError, match="b.json exists"):
        with atomic_outputs([a, b], overwrite=False) as (ta, tb):
            ta.write_bytes(b"A")
            tb.write_bytes(b"B")
            b.write_bytes(b"other")  # appears before the commit: a must not be left alone
    assert files(tmp_path) == ["b.json"] and b.read_bytes() == b"other"


def test_sigterm_during_a_render_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    real_save = Image.Image.save

    def save_then_terminated(self, fp, *args, **kwargs):
        real_save(self, fp, *args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # arrives while the temporary is complete, uncommitted

    monkeypatch.setattr(Image.Image, "save", save_then_terminated)
    assert main(["render", "fig2-top", *SMALL, "-o", str(tmp_path / "out.png")]) == 143
    assert capsys.readouterr().err == "softraster: terminated\n"
    assert files(tmp_path) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # main() put the handler back


def test_sigint_while_the_temporary_is_made_leaves_nothing(tmp_path, monkeypatch):
    real_mkstemp = tempfile.mkstemp

    def mkstemp_then_interrupt(*args, **kwargs):
        made = real_mkstemp(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # before the caller has recorded the name
        return made

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(tmp_path / "out.png", overwrite=False) as tmp:
            tmp.write_bytes(b"x")
    assert files(tmp_path) == []


def test_compare_leaves_no_first_output_when_the_second_fails(tmp_path, monkeypatch):
    a = tmp_path / "a.png"
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(a)
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(sr.compare.ComparisonReport, "to_json", lambda self, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        main(["compare", str(a), str(a), "--heatmap", str(out / "h.png"), "--json", str(out / "r.json")])
    assert files(out) == []


# ---- images ------------------------------------------------------------------------------


@pytest.mark.parametrize("depth, color_type, channels, mode", [(16, 2, 3, "16-bit RGB"), (16, 6, 4, "16-bit RGBA"),
                                                               (16, 0, 1, "16-bit grayscale"), (4, 0, 1, "4-bit grayscale")])  # fmt: skip
def test_png_not_8_bits_per_channel_is_refused_naming_the_mode(tmp_path, capsys, depth, color_type, channels, mode):
    row = b"\0" + bytes(range(256))[: (3 * depth * channels + 7) // 8]
    path = tmp_path / "deep.png"
    path.write_bytes(png_bytes(3, 2, depth, color_type, row * 2))
    with pytest.raises(ImageFormatError, match=f"deep.png: a {mode} PNG is not 8 bits per channel"):
        load_image(path)
    assert main(["compare", str(path), str(path)]) == 2
    assert f"a {mode} PNG is not 8 bits per channel" in capsys.readouterr().err


def test_palette_pngs_of_any_index_depth_are_8_bit_colour(tmp_path):
    im = Image.fromarray(np.array([[0, 1], [1, 0]], np.uint8), mode="P")
    im.putpalette([10, 20, 30, 200, 100, 0])
    im.save(tmp_path / "p.png", bits=1)
    assert_array_equal(load_image(tmp_path / "p.png"), [[[10, 20, 30], [200, 100, 0]], [[200, 100, 0], [10, 20, 30]]])


def test_decompression_bomb_is_refused_from_the_header_without_warnings(tmp_path, capsys):
    side = 10_000  # 100 megapixels, a few kB compressed
    path = tmp_path / "bomb.png"
    path.write_bytes(png_bytes(side, side, 8, 0, (b"\0" + bytes(side)) * 16))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(LimitError, match=f"bomb.png: 10000 x 10000 is 100,000,000 pixels, more than the {MAX_PIXELS:,}"):
            load_image(path)
        with pytest.raises(LimitError, match="b.png: 10000 x 10000 is 100,000,000 pixels"):
            decode_png(path.read_bytes(), "b.png")  # a batch worker's decoder
    assert caught == []
    assert main(["compare", str(path), str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "100,000,000 pixels" in err and "Warning" not in err


def test_npy_headers_are_checked_before_reading(tmp_path):
    path = tmp_path / "huge.npy"
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "|u1", "fortran_order": False, "shape": (1 << 20, 1 << 20, 3)})
    with pytest.raises(LimitError, match="1048576 x 1048576 is"):
        load_image(path)
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "|u1", "fortran_order": False, "shape": (4, 4, 3)})
        f.write(bytes(10))
    with pytest.raises(ImageFormatError, match=r"truncated: shape \(4, 4, 3\) needs 48 bytes of data, the file has 10"):
        load_image(path)
    frame = np.arange(24, dtype=np.uint8).reshape(2, 4, 3)
    np.save(tmp_path / "f.npy", np.asfortranarray(frame))
    assert_array_equal(load_image(tmp_path / "f.npy"), frame)



@pytest.mark.parametrize("shape", [(0, 0, 4), (0, 5, 4), (3, 0, 3)])
def test_an_empty_npy_is_refused_with_or_without_alpha(tmp_path, shape):
    path = tmp_path / "empty.npy"
    np.save(path, np.zeros(shape, np.uint8))
    for read in (load_image, load_image_with_facts):  # the diagnosis keeps a 4-channel file's alpha
        with pytest.raises(ImageFormatError, match=r"empty.npy: empty image, shape"):
            read(path)

# ---- the API's error classes -------------------------------------------------------------


@pytest.mark.parametrize("tiny", [1e-39, 1e-45, 3e-39])
def test_a_tiny_light_direction_is_normalised(tiny):
    assert_array_equal(sr.DirectionalLight((tiny, 0.0, 0.0)).direction, [1.0, 0.0, 0.0])
    assert_array_equal(sr.DirectionalLight((0.0, -tiny, 0.0)).direction, [0.0, -1.0, 0.0])


def test_the_default_light_direction_keeps_its_bits():
    v = np.array([-1.0, 1.0, 0.5], np.float32)
    assert_array_equal(sr.DirectionalLight().direction, v / np.sqrt(np.sum(v * v, dtype=np.float32)))


# ---- the CLI's one line ------------------------------------------------------------------


def test_no_opengl_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    from softraster import gl_context
    from softraster.backends import gl_backend  # imported before patching: it binds the name

    def no_gl(*args, **kwargs):
        raise sr.GLUnavailableError("cannot create a headless OpenGL 4.3 context (moderngl, EGL): Exception: no display\n"
                                    "Libraries missing: libEGL.so.1 (libegl1).\n" + gl_context.INSTALL_HINT)  # fmt: skip

    monkeypatch.setattr(gl_backend, "create_context", no_gl)
    assert main(["render", "fig2-top", *SMALL, "--backend", "gl", "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("softraster render: error: cannot create a headless OpenGL 4.3 context")
    assert "Libraries missing: libEGL.so.1 (libegl1)" in err and "moderngl" in err and "Mesa" in err
    assert files(tmp_path) == []


@pytest.mark.parametrize("exc, says", [(MemoryError, "out of memory"), (RecursionError, "nested too deeply")])
def test_memory_and_recursion_errors_are_one_line(tmp_path, monkeypatch, capsys, exc, says):
    def fails(*args, **kwargs):
        raise exc()

    monkeypatch.setattr("softraster.formats.comp3811bin.open_input", fails)
    mesh = tmp_path / "m.comp3811bin"
    save_comp3811bin(mesh, make_cylinder(True, 3))
    scene = tmp_path / "s.toml"
    scene.write_text(f'[[mesh]]\nname = "m"\npath = "{mesh.name}"\n[[draw]]\nmesh = "m"\n')
    assert main(["render", str(scene), *SMALL, "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err


def test_library_warnings_do_not_reach_stderr(tmp_path, capsys):
    # a PLY whose face list is empty: plyfile's loadtxt warns "input contained no data"
    path = tmp_path / "m.ply"
    path.write_bytes(ply_header(3, 1, "ascii") + b"0 0 0\n1 0 0\n0 1 0\n0        \n")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["convert", str(path), str(tmp_path / "m.comp3811bin")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Warning" not in err and "face 0: vertex_indices has 0 vertices" in err
