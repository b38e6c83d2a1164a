"""cli.outputs: output paths checked (and folders made) before any work; atomic image and figure writes."""

from __future__ import annotations

import numpy as np
import pytest

from cabletrack.cli.outputs import OutputError, check_folder, check_output, save_figure, write_image


def test_folders_are_made(tmp_path):
    p = check_output(tmp_path / "a" / "b" / "x.png", "-o", suffixes=(".png",))
    assert p.parent.is_dir() and not p.exists()
    assert check_folder(tmp_path / "c" / "d", "--out").is_dir()


@pytest.mark.parametrize("make, rel, kw, needles", [
    (lambda d: (d / "f").write_text("x"), "f/x.png", {}, ("regular file", "'", "f")),
    (lambda d: (d / "f").write_text("x"), "f/g/h/x.png", {}, ("regular file",)),
    (lambda d: (d / "dir").mkdir(), "dir", {}, ("is a folder", "file name")),
    (lambda d: None, "x.jpg", {"suffixes": (".png",)}, ("'", "x.jpg", ".png")),
    (lambda d: (d / "imgs").mkdir(), "imgs/cov.png", {"inputs": ["{d}/imgs"]}, ("input folder", "imgs")),
    (lambda d: (d / "in.json").write_text("{}"), "in.json", {"inputs": ["{d}/in.json"]}, ("also an input",)),
])
def test_refused_outputs(tmp_path, make, rel, kw, needles):
    make(tmp_path)
    kw = {k: [str(v).replace("{d}", str(tmp_path)) for v in vals] if k == "inputs" else vals for k, vals in kw.items()}
    with pytest.raises(OutputError) as err:
        check_output(tmp_path / rel, "-o", **kw)
    assert err.value.key == "-o" and err.value.value == str(tmp_path / rel) and err.value.expected
    for n in needles:
        assert n in err.value.format_message()


def test_into_inputs_when_asked(tmp_path):
    (tmp_path / "imgs").mkdir()
    assert check_output(tmp_path / "imgs" / "c.png", "-o", inputs=[tmp_path / "imgs"], into_inputs=True)


def test_folder_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is a regular file; expected a folder"):
        check_folder(tmp_path / "f", "--out")
    (tmp_path / "in").mkdir()
    with pytest.raises(OutputError, match="inside the input folder"):
        check_folder(tmp_path / "in" / "out", "--out", inputs=[tmp_path / "in"])


def test_write_image_round_trip_and_no_clobber(tmp_path):
    import cv2

    img = (np.arange(64 * 48) % 251).astype(np.uint8).reshape(48, 64)
    p = write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(cv2.imread(str(p), cv2.IMREAD_UNCHANGED), img)
    good = p.read_bytes()
    with pytest.raises(ValueError, match="cannot write"):
        write_image(tmp_path / "a.nope", img)
    assert p.read_bytes() == good and sorted(x.name for x in tmp_path.iterdir()) == ["a.png"]


def test_save_figure(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [0, 1])
    p = save_figure(fig, tmp_path / "f.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
