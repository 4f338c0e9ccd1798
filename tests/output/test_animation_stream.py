"""The film written frame by frame (issue 24): the same bytes as Pillow's ``save_all``, and
never more than a few frames alive at once (the peak-memory figures are in
``benchmarks/animation_memory.py``)."""

from __future__ import annotations

import io
import weakref

import pytest

from locsec.config.scenario import letter_scenario
from locsec.output import animation
from locsec.output.gif import GifStream
from locsec.output.picture_files import MARK


@pytest.fixture(scope="module")
def film_frames():
    data = animation.animation_data(letter_scenario(), particles=100, resolution=16)
    film = animation.animation_figure(data)
    images = list(animation._palette(animation.frames(film, data.steps, dpi=30)))
    import matplotlib.pyplot as plt

    plt.close(film.figure)
    return data, images


def _pillow(images, duration=200, **extra):
    out = io.BytesIO()
    images[0].save(
        out,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=0,
        **extra,
    )
    return out.getvalue()


def _streamed(images, duration=200):
    out = io.BytesIO()
    stream = GifStream(out, duration=duration, loop=0)
    for image in images:
        stream.append(image)
    stream.close()
    return out.getvalue()


@pytest.mark.parametrize(
    "picks",
    [
        "all",
        [0, 1, 2, 3],
        [0, 0, 1, 1, 1, 2],  # identical consecutive frames: one frame, the durations added
        [3],  # one frame: Pillow's single-frame file
        [3, 3],
        [2, 5, 2, 5],
    ],
)
def test_stream_writes_pillows_bytes(film_frames, picks):
    _, images = film_frames
    chosen = images if picks == "all" else [images[i] for i in picks]
    assert _streamed(chosen) == _pillow(chosen)


def test_animate_keeps_only_a_few_frames_alive(film_frames, tmp_path, monkeypatch):
    # every drawn frame is watched; the largest number alive at once must not grow with the
    # frames (0.4.0 held all 11 before writing the first byte)
    data, _ = film_frames
    alive = {"now": 0, "most": 0}

    def gone() -> None:
        alive["now"] -= 1

    drawn = animation.frames

    def watched(*args, **kwargs):
        for image in drawn(*args, **kwargs):
            alive["now"] += 1
            alive["most"] = max(alive["most"], alive["now"])
            weakref.finalize(image, gone)
            yield image

    monkeypatch.setattr(animation, "frames", watched)
    out = animation.animate(data, tmp_path / "run.gif", fps=5, dpi=30)
    assert alive["most"] <= 2
    reference = tmp_path / "reference.gif"
    # the same file as before the stream, with locsec's mark (locsec.output.picture_files)
    reference.write_bytes(_pillow(list(film_frames[1]), comment=MARK))
    assert out.read_bytes() == reference.read_bytes()


def test_empty_stream_is_refused():
    with pytest.raises(ValueError, match="at least one frame"):
        GifStream(io.BytesIO(), 100).close()
