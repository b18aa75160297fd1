"""The render defaults the ``render`` command shows, apart from ``sgpred.render`` (matplotlib, torch) so
that ``sgpred --help`` reads them cheaply: each is written here once (the CLI's ``[default: ...]``, the
API's keyword and ``sgpred.render`` read it)."""

from __future__ import annotations

GIF_FPS = 10.0  # frames per second of a --frames GIF: 10 = real time at 10 Hz
DEFAULT_DPI = 120  # dots per inch of a PNG (the picture is 7.5 in wide)
