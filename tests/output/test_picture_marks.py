"""A file locsec did not write is never replaced unasked by ``map``, ``animate`` or the API
(issue 24: they overwrote any file): every picture and film locsec writes carries the word
``locsec`` in its format's field for the writing program, and an existing file without it is
refused before anything is computed, unless ``--force`` (``force=True``)."""

from __future__ import annotations

import io
import shutil

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest

from locsec.cli import main
from locsec.config.scenario import letter_scenario
from locsec.errors import LocsecError
from locsec.output import animation, maps
from locsec.output.gif import GifStream
from locsec.output.picture_files import MARK, check_output_file, written_by_locsec

SMALL = {"runs": 2, "particles": 30, "resolution": 12, "bound": False, "dpi": 20}


@pytest.fixture(scope="module")
def film():
    return animation.animation_data(letter_scenario(), particles=30, resolution=10)


def _foreign(path, suffix):
    """A real file of the format, written by matplotlib (not locsec)."""
    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [0, 1])
    fig.savefig(path, format=suffix[1:], dpi=20)
    plt.close(fig)


@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg"])
def test_a_map_is_marked_and_replaced_a_foreign_file_is_refused(tmp_path, suffix):
    ours = maps.write_map(letter_scenario(), tmp_path / f"map{suffix}", **SMALL)
    assert written_by_locsec(ours)
    first = ours.read_bytes()
    assert maps.write_map(letter_scenario(), ours, **SMALL).read_bytes() == first  # replaced
    theirs = tmp_path / f"theirs{suffix}"
    _foreign(theirs, suffix)
    before = theirs.read_bytes()
    assert not written_by_locsec(theirs)
    with pytest.raises(LocsecError, match=r"exists and locsec did not write it.*force=True"):
        maps.write_map(letter_scenario(), theirs, **SMALL)
    assert theirs.read_bytes() == before
    maps.write_map(letter_scenario(), theirs, **SMALL, force=True)
    assert written_by_locsec(theirs)


def test_a_frame_and_a_gif_are_marked(tmp_path, film):
    frame = animation.write_frame(film, 1, tmp_path / "frame.png", dpi=20)
    gif = animation.animate(film, tmp_path / "film.gif", dpi=20)
    assert written_by_locsec(frame) and written_by_locsec(gif)
    for path in (frame, gif):
        theirs = tmp_path / f"theirs{path.suffix}"
        theirs.write_bytes(path.read_bytes().replace(MARK.encode(), b"x" * len(MARK)))
        with pytest.raises(LocsecError, match="did not write it"):
            check_output_file(theirs, (path.suffix,), "out")
        check_output_file(theirs, (path.suffix,), "out", force=True)


@pytest.mark.skipif(animation._ffmpeg_path() is None, reason="no ffmpeg")
def test_an_mp4_is_marked(tmp_path, film):
    assert written_by_locsec(animation.animate(film, tmp_path / "film.mp4", dpi=20))


def test_the_gif_comment_is_pillows(film):
    # The stream with the mark writes what Pillow's save_all writes with the same comment.
    fig = animation.animation_figure(film)
    images = list(animation._palette(animation.frames(fig, 3, dpi=20)))
    plt.close(fig.figure)
    out = io.BytesIO()
    stream = GifStream(out, duration=200, loop=0, comment=MARK)
    for image in images:
        stream.append(image)
    stream.close()
    pillow = io.BytesIO()
    images[0].save(
        pillow, "GIF", save_all=True, append_images=images[1:], duration=200, loop=0, comment=MARK
    )
    assert out.getvalue() == pillow.getvalue()


def test_cli_refuses_a_foreign_file_before_computing_and_force_replaces_it(tmp_path, capsys):
    theirs = tmp_path / "thesis-figure.png"
    _foreign(theirs, ".png")
    before = theirs.read_bytes()
    argv = ["map", "letter", "--out", str(theirs), "--runs", "2", "--resolution", "12"]
    argv += ["--particles", "30", "--no-bound"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and locsec did not write it" in err
    assert "--force" in err and theirs.read_bytes() == before
    assert main([*argv, "--force"]) == 0
    assert written_by_locsec(theirs)
    assert main(argv) == 0  # locsec's own file is replaced without asking
    shutil.copy(theirs, tmp_path / "copy.png")
    assert written_by_locsec(tmp_path / "copy.png")


def test_the_mark_is_found_in_a_large_files_trailer(tmp_path):
    # A PDF's Info dictionary (and an MP4's metadata) come after the data: a large file's
    # mark is at its end, beyond the head that is read.
    big = tmp_path / "big.pdf"
    big.write_bytes(b"%PDF-1.4\n" + b"0" * (3 << 20) + b"<< /Creator (locsec) >>\n%%EOF\n")
    assert written_by_locsec(big)
    big.write_bytes(b"%PDF-1.4\n" + b"0" * (3 << 20) + b"<< /Creator (other) >>\n%%EOF\n")
    assert not written_by_locsec(big)


def test_a_file_that_only_mentions_the_word_is_not_locsecs(tmp_path):
    # A talk recording that says locsec, an SVG titled locsec, a PNG by "locsec-lookalike": the
    # mark is the whole writing-program field, not the word anywhere.
    talk = tmp_path / "talk.mp4"
    talk.write_bytes(b"\x00\x00\x00\x18ftypisom" + b"\x00" * 12 + b"this is my locsec talk")
    fig, _ = plt.subplots(figsize=(1, 1))
    titled, lookalike = tmp_path / "titled.svg", tmp_path / "lookalike.png"
    fig.savefig(titled, format="svg", metadata={"Title": "locsec", "Creator": "inkscape"})
    fig.savefig(lookalike, format="png", metadata={"Software": "locsec-lookalike by someone"})
    plt.close(fig)
    for path in (talk, titled, lookalike):
        assert not written_by_locsec(path), path.name
        with pytest.raises(LocsecError, match="did not write it"):
            check_output_file(path, (path.suffix,), "out")
