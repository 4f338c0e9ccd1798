"""The ``locsec`` command: a thin layer over :mod:`locsec.studies`.

- :mod:`.signals`: interrupts and output streams (imported first: when this is the program,
  an interrupt during the imports is already one line);
- :mod:`.options`: the types of the options; :mod:`.parser`: the subcommands and their options;
- :mod:`.overrides`: ``--set FIELD=VALUE`` read and applied to a scenario;
- :mod:`.commands`: the commands that compute; :mod:`.pictures`: ``map`` and ``animate``;
- :mod:`.program`: :func:`main`, the one-line errors and the exit codes.
"""

from __future__ import annotations

from locsec.cli import signals  # noqa: F401  (first: see above)
from locsec.cli.program import main

__all__ = ["main"]
