"""Make the README's map and animation still in ``docs/``.

``python docs/make_maps.py`` writes

- ``docs/map.png``: ``locsec map letter`` at its defaults (det J over the plane, the nominal path,
  the scenario's controller, taylor alpha = 4.5, over 20 runs, and the PCRB panel);
- ``docs/animation_frame.png``: the middle frame (t = 5 of 10) of ``locsec animate letter``
  (run 0 at the scenario's defaults), the same picture the GIF shows at that step.

Both come from the library (:func:`locsec.output.maps.write_map`,
:func:`locsec.output.animation.write_frame`) with the letter's seed, so the same command gives the
same figures. ``--gif`` also writes ``docs/animation.gif`` (the whole film, about 0.2 MB).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from locsec.output import animation, maps

DOCS = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gif", action="store_true", help="also write docs/animation.gif")
    args = parser.parse_args(argv)
    written = [maps.write_map("letter", DOCS / "map.png", force=True)]
    film = animation.animation_data("letter", run=0)
    written.append(animation.write_frame(film, film.steps // 2, DOCS / "animation_frame.png", force=True))
    if args.gif:
        written.append(animation.animate(film, DOCS / "animation.gif"))
    for path in written:
        print(f"wrote {path}")
    return written


if __name__ == "__main__":
    main()
