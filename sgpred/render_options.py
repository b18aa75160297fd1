"""The options of render and export, declared once (``sgpred.options.option``): the ``render`` and
``export`` commands' flags, the API's keywords (``api.render``, ``api.export``), their checks and their
``[default: ...]`` help come from these fields. Apart from ``sgpred.render`` and ``sgpred.export``
(matplotlib, pandas, torch) so that ``sgpred --help`` reads them cheaply; those read the defaults here."""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.options import OPTIONS_PANEL, default_text, option, validate_options

GIF_FPS = 10.0  # frames per second of a --frames GIF: 10 = real time at 10 Hz
DEFAULT_DPI = 120  # dots per inch of a PNG (the picture is 7.5 in wide)
DPI_RANGE = (20, 1200)  # the dots per inch a PNG may have
DEFAULT_RADIUS = 30.0  # m around the track of ``around``
EXPORT_FORMATS = ("graphml", "json")  # sgpred.export.FORMATS' keys


@dataclass(frozen=True)
class RenderOptions:
    """How render draws (``sgpred.render.DrawOptions``) and animates; checked when made. ``edges``: text
    ("lon,int") or a sequence of relation types, checked against the registry when drawn; ``radius``
    None: ``DEFAULT_RADIUS``, and only with ``around``."""

    fps: float = option(
        GIF_FPS, "GIF frames per second (10 = real time).", panel=OPTIONS_PANEL, positive=True
    )
    edges: str | tuple[str, ...] | None = option(
        None, "Relation types to draw, e.g. lon,int (default: all).", panel=OPTIONS_PANEL, metavar="TYPES"
    )
    labels: bool = option(
        True, "Distance labels on the edges (track ids stay).", panel=OPTIONS_PANEL, negatable=True
    )
    around: str | int | None = option(
        None, "Zoom: a square view around this track id.", panel=OPTIONS_PANEL, metavar="TRACK"
    )
    radius: float | None = option(
        None,
        "Half the side of the --around view in m",
        default_text=default_text(DEFAULT_RADIUS),
        panel=OPTIONS_PANEL,
        metavar="M",
        positive=True,
    )
    dpi: int = option(
        DEFAULT_DPI,
        "Dots per inch of a PNG (the picture is 7.5 in wide).",
        panel=OPTIONS_PANEL,
        minimum=DPI_RANGE[0],
        maximum=DPI_RANGE[1],
    )

    def __post_init__(self) -> None:
        validate_options(self)


@dataclass(frozen=True)
class ExportOptions:
    """How export writes a scene graph; checked when made."""

    format: str | None = option(
        None,
        "File format (default: by --out's suffix, else graphml).",
        panel=OPTIONS_PANEL,
        choices=EXPORT_FORMATS,
    )

    def __post_init__(self) -> None:
        validate_options(self)
