"""A GIF written frame by frame, as the frames are drawn (:class:`GifStream`).

Pillow's ``save(..., save_all=True, append_images=...)`` keeps every frame of the film in memory
until it writes the file (its GIF writer compares each frame with the previous one and merges
identical frames' durations before writing): a 20 000-step film held gigabytes. The stream here
makes the same decisions one frame late: it keeps only the last frame written (to take the
difference with) and the one waiting for its duration, so memory does not grow with the frames,
and it writes the same bytes as Pillow's writer (``tests/output/test_animation_stream.py`` compares
them). It uses the frame-level helpers of Pillow's ``GifImagePlugin`` (the same ones its
``save_all`` calls) in the order that function does.
"""

from __future__ import annotations

from typing import IO, Any

__all__ = ["GifStream"]


class GifStream:
    """Write a looping GIF one frame at a time (``append``), then ``close``.

    Parameters
    ----------
    fp : binary file
        Open for writing; it is not closed.
    duration : int
        Milliseconds per frame.
    loop : int
        Loop count of the GIF's Netscape extension (0: forever).
    comment : str, optional
        The file's comment extension (Pillow's ``comment``), e.g. the writing program's name.
    """

    def __init__(
        self, fp: IO[bytes], duration: int, loop: int = 0, comment: str | None = None
    ) -> None:
        self._fp = fp
        self._duration = int(duration)
        self._loop = int(loop)
        self._comment = comment
        self._first: Any = None  # the first frame (its encoderinfo is the file's)
        self._previous: Any = None  # the last frame kept, the base of the next delta
        self._pending: tuple[Any, Any, dict[str, Any]] | None = None  # (frame, bbox, info)
        self._written = 0  # frames written to fp
        self._count = 0

    def append(self, image: Any) -> None:
        """Add one frame (a PIL image: ``P`` mode with one palette for all frames is the
        smallest file)."""
        from PIL import GifImagePlugin as gif
        from PIL import ImageChops

        if self._first is None:
            first = image.copy()
            first.encoderinfo = {"duration": self._duration, "loop": self._loop, "optimize": True}
            if self._comment:
                first.encoderinfo["comment"] = self._comment
            self._first = first
        base = self._first
        im_frame = gif._normalize_mode(image.copy())
        if self._count == 0:
            for k, v in im_frame.info.items():
                if k != "transparency" and isinstance(k, str):
                    base.encoderinfo.setdefault(k, v)
        info = base.encoderinfo.copy()
        if "transparency" in im_frame.info:
            info.setdefault("transparency", im_frame.info["transparency"])
        im_frame = gif._normalize_palette(im_frame, None, info)
        self._count += 1
        diff_frame = None
        bbox = None
        if self._pending is not None and self._previous is not None:
            delta, bbox = gif._getbbox(self._previous, im_frame)
            if not bbox:  # identical to the previous frame: it lasts longer
                if info.get("duration"):
                    held = self._pending[2]
                    held["duration"] = held.get("duration", 0) + info["duration"]
                return
            if info.get("optimize") and im_frame.mode != "1":
                if "transparency" not in info:
                    try:
                        palette = im_frame.palette
                        # (a "P" frame: RGB frames are quantised by _normalize_mode)
                        info["transparency"] = palette._new_color_index(im_frame)  # type: ignore[union-attr]
                    except ValueError:
                        pass
                if "transparency" in info:  # unchanged pixels become transparent
                    if delta.mode == "RGBA":
                        r, g, b, a = delta.split()
                        delta = ImageChops.lighter(
                            ImageChops.lighter(r, g), ImageChops.lighter(b, a)
                        )
                    unchanged = delta.point([255, *(0,) * 255], "1")
                    diff_frame = im_frame.copy()
                    diff_frame.paste(info["transparency"], mask=unchanged)
        self._previous = im_frame
        self._flush()
        self._pending = (diff_frame or im_frame, bbox, info)

    def _flush(self) -> None:
        """Write the frame waiting for its duration (the first one with the file's header)."""
        from PIL import GifImagePlugin as gif

        if self._pending is None:
            return
        frame, bbox, info = self._pending
        if not bbox:
            for chunk in gif._get_global_header(frame, info):
                self._fp.write(chunk)
            offset = (0, 0)
        else:
            info["include_color_table"] = True
            if bbox != (0, 0, *frame.size):
                frame = frame.crop(bbox)
            offset = bbox[:2]
        gif._write_frame_data(self._fp, frame, offset, info)
        self._written += 1
        self._pending = None

    def close(self) -> int:
        """Write the last frame and the trailer; return the frames in the file (identical
        consecutive frames count once)."""
        if self._first is None:
            raise ValueError("a GIF needs at least one frame")
        if self._written == 0:  # one distinct frame: Pillow's single-frame file
            assert self._pending is not None
            self._first.encoderinfo = {}  # Image.save merges it with its own parameters
            self._first.save(
                self._fp,
                format="GIF",
                duration=self._pending[2].get("duration", self._duration),
                loop=self._loop,
            )
            self._pending = None
            return 1
        self._flush()
        self._fp.write(b";")
        self._fp.flush()
        return self._written
