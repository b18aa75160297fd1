"""The options of PandaSet's convert, declared once (``sgpred.options.option``): the ``sgpred convert
pandaset`` flags, their help and ``[default: ...]`` and the API's keywords come from these fields. Kept
apart from ``sgpred.datasets.pandaset`` (pandas, scipy) so that ``sgpred --help`` reads them cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_bool, check_float, check_int, option

# The PandaSet car is a Chrysler Pacifica: 5.17 m long, 2.02 m wide without mirrors.
EGO_LENGTH = 5.2
EGO_WIDTH = 2.0


@dataclass(frozen=True)
class ConvertOptions:
    """Parameters of the conversion (recorded in the manifest, in field order)."""

    max_range: float = option(  # m from the ego in the same frame; inf keeps everything
        80.0, "Drop objects farther than this from the ego in that frame (m; inf: keep).", panel=OPTIONS_PANEL
    )
    keep_static: bool = option(
        False, "Keep cones, signs, barriers, towed objects (as agent_type other).", panel=OPTIONS_PANEL
    )
    filter_order: int = option(2, "Butterworth low-pass order for velocities.", panel=OPTIONS_PANEL)
    cutoff_hz: float = option(  # must be below half the frame rate (5 Hz at 10 Hz): checked per sequence
        1.0, "Low-pass cut-off (Hz), below half the frame rate.", panel=OPTIONS_PANEL
    )
    ego_length: float = option(EGO_LENGTH, "Length of the ego's box (m).", panel=OPTIONS_PANEL)
    ego_width: float = option(EGO_WIDTH, "Width of the ego's box (m).", panel=OPTIONS_PANEL)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check every field (OptionError naming the key); an int given for a float is stored as one."""
        max_range = self.max_range
        if isinstance(max_range, bool) or not isinstance(max_range, int | float) or not max_range > 0:
            raise OptionError("max_range", f"must be > 0 (got {max_range}); use inf to keep all")
        object.__setattr__(self, "max_range", float(max_range))
        check_bool("keep_static", self.keep_static)
        check_int("filter_order", self.filter_order, minimum=1, maximum=8)
        for key in ("cutoff_hz", "ego_length", "ego_width"):
            object.__setattr__(self, key, check_float(key, getattr(self, key), positive=True))
