"""The options of ``synth interaction``, declared once (``sgpred.options.option``): the command's flags,
their help and ``[default: ...]`` and ``api.synth("interaction", ...)``'s keywords come from these fields.
Kept apart from ``sgpred.synth.interaction`` (numpy, lanelet2) so that ``sgpred --help`` reads them
cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.options import OPTIONS_PANEL, option, validate_options

SEED_HELP = "Random seed (default: the global --seed)."  # every synth command's --seed


@dataclass(frozen=True)
class StageOptions:
    """The options of ``synth interaction`` (``sgpred.api.synth("interaction", ...)``), checked on creation.

    ``duration`` is in seconds of traffic (10 Hz); ``vehicles`` enter during each recording,
    ``pedestrians`` cross the road; ``recordings`` (``vehicle_tracks_NNN``) are one scene each.
    """

    seed: int = option(0, SEED_HELP, default_text="", panel=OPTIONS_PANEL)  # the command: the global --seed
    duration: float = option(
        60.0, "Seconds of traffic (10 Hz).", minimum=1.0, click_range=True, panel=OPTIONS_PANEL
    )
    vehicles: int = option(
        24, "Vehicles entering during the recording.", minimum=0, click_range=True, panel=OPTIONS_PANEL
    )
    pedestrians: int = option(
        4, "Pedestrians crossing the road.", minimum=0, click_range=True, panel=OPTIONS_PANEL
    )
    recordings: int = option(
        1,
        "Recordings (vehicle_tracks_NNN), one scene each.",
        minimum=1,
        click_range=True,
        panel=OPTIONS_PANEL,
    )

    def __post_init__(self) -> None:
        """The one check of every option (its declaration's); ``duration`` becomes a float."""
        validate_options(self)
        object.__setattr__(self, "duration", float(self.duration))

    def params(self) -> dict[str, float | int]:
        """The stage's manifest parameters (what makes a rerun skip itself)."""
        return {
            "seed": self.seed,
            "duration_s": self.duration,
            "vehicles": self.vehicles,
            "pedestrians": self.pedestrians,
            "recordings": self.recordings,
        }
