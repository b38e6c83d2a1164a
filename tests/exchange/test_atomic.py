"""Atomic writes: round trips, a failing writer leaves the old file and no temporary, the suffix is kept."""

import json

import numpy as np
import pytest

from cabletrack.exchange.atomic import atomic_path, temporary_name, write_bytes, write_json, write_text


def _listing(d):
    return sorted(p.name for p in d.iterdir())


def test_text_bytes_json_round_trip(tmp_path):
    t = write_text(tmp_path / "a.txt", "héllo\nworld\n")
    assert t.read_text(encoding="utf-8") == "héllo\nworld\n"
    b = write_bytes(tmp_path / "b.bin", bytes(range(256)))
    assert b.read_bytes() == bytes(range(256))
    doc = {"x": 1.5, "y": [1, 2, 3], "s": "é"}
    j = write_json(tmp_path / "c.json", doc)
    assert json.loads(j.read_text()) == doc
    assert j.read_text().endswith("\n")
    assert _listing(tmp_path) == ["a.txt", "b.bin", "c.json"]


def test_overwrite_replaces_content(tmp_path):
    p = tmp_path / "a.txt"
    write_text(p, "old, and longer than the new text")
    write_text(p, "new")
    assert p.read_text() == "new"


def test_raising_writer_leaves_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "result.png"
    old = b"\x89PNG old bytes \x00\xff"
    p.write_bytes(old)
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"half a file")
            raise RuntimeError("the writer failed half way")
    assert p.read_bytes() == old
    assert _listing(tmp_path) == ["result.png"]


def test_unserialisable_json_leaves_old_file(tmp_path):
    p = tmp_path / "s.json"
    p.write_text('{"ok": true}\n')
    with pytest.raises(TypeError):
        write_json(p, {"bad": object()})
    assert p.read_text() == '{"ok": true}\n'
    assert _listing(tmp_path) == ["s.json"]


def test_writer_that_writes_nothing_raises_and_leaves_old_file(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("old")
    with pytest.raises(FileNotFoundError):
        with atomic_path(p):
            pass
    assert p.read_text() == "old"
    assert _listing(tmp_path) == ["x.yaml"]


def test_temporary_keeps_suffix_and_directory(tmp_path):
    for name in ("plot.png", "cams.yaml", "arrays.npz", "frame.truth.json"):
        t = temporary_name(tmp_path / name)
        assert t.parent == tmp_path and t.suffix == (tmp_path / name).suffix and t.name.startswith(".")
    assert temporary_name(tmp_path / "a.png") != temporary_name(tmp_path / "a.png")


def test_path_writers_pick_the_format_from_the_suffix(tmp_path):
    # np.savez appends .npz unless the name ends in it; cv2.imwrite and savefig choose by extension
    cv2 = pytest.importorskip("cv2")
    img = (np.arange(48, dtype=np.uint8).reshape(6, 8))
    with atomic_path(tmp_path / "img.png") as tmp:
        assert cv2.imwrite(str(tmp), img)
    assert np.array_equal(cv2.imread(str(tmp_path / "img.png"), cv2.IMREAD_UNCHANGED), img)
    with atomic_path(tmp_path / "a.npz") as tmp:
        np.savez_compressed(tmp, x=np.arange(3))
    assert np.array_equal(np.load(tmp_path / "a.npz")["x"], np.arange(3))
    from matplotlib.figure import Figure

    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    with atomic_path(tmp_path / "f.svg") as tmp:
        fig.savefig(tmp)
    assert (tmp_path / "f.svg").read_text().lstrip().startswith("<?xml")
    assert _listing(tmp_path) == ["a.npz", "f.svg", "img.png"]
