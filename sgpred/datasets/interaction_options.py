"""The options of INTERACTION's convert, declared once (``sgpred.options.option``): the ``sgpred convert
interaction`` flags, their help and the API's keywords come from these fields. Kept apart from
``sgpred.datasets.interaction`` (numpy, pyarrow) so that ``sgpred --help`` reads them cheaply."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sgpred.datasets.base import check_path
from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_bool, option

AUTO = "auto"

# The official devkit's synthetic test recording (recorded_trackfiles/.TestScenarioForScripts/): not
# traffic, left out unless asked for (``include_test_scenario``) or named as ROOT itself.
TEST_SCENARIO = ".TestScenarioForScripts"


@dataclass(frozen=True)
class ConvertOptions:
    """Parameters of the conversion. ``maps``: folder of ``<location>.osm`` (default: a ``maps/`` folder
    beside the recordings); ``split``: the official validation list, or ``"auto"`` for one found under
    the root; ``no_split``: set no train/val split; ``include_test_scenario``: convert the devkit's
    synthetic test recording (``TEST_SCENARIO``) too; ``cache``: the folder that maps found inside a zip
    archive are extracted into, under ``maps/`` (the convert stage sets the workspace's ``cache/``; API
    only, no flag)."""

    maps: Path | None = option(
        None,
        "Folder of <location>.osm maps (default: maps/ beside recorded_trackfiles/).",
        panel=OPTIONS_PANEL,
    )
    split: Path | str = option(
        AUTO,
        "Official validation list (location lines, then vehicle_tracks_NNN lines); "
        "default: a validation-set-list*.txt found under ROOT.",
        default_text="",  # the help says what "auto" does
        panel=OPTIONS_PANEL,
    )
    no_split: bool = option(False, "Set no train/val split.", panel=OPTIONS_PANEL)
    include_test_scenario: bool = option(
        False,
        f"Also convert the devkit's synthetic {TEST_SCENARIO} recording (left out by default: it is not "
        "traffic).",
        panel=OPTIONS_PANEL,
    )
    cache: Path | None = option(
        None, "Folder that maps inside a zip archive are extracted into (default WORKSPACE/cache)."
    )  # no panel: set by the convert stage, not a flag

    def __post_init__(self) -> None:
        object.__setattr__(self, "maps", check_path("maps", self.maps, optional=True))
        object.__setattr__(self, "cache", check_path("cache", self.cache, optional=True))
        check_bool("include_test_scenario", self.include_test_scenario)
        if not (isinstance(self.split, str) and self.split == AUTO):
            object.__setattr__(self, "split", check_path("split", self.split))
        check_bool("no_split", self.no_split)
        if self.no_split and self.split != AUTO:
            raise OptionError("no_split", "cannot be combined with a split file")

    @property
    def split_list(self) -> Path | str | None:
        """What ``discover`` takes: a list file, ``"auto"``, or None for no split."""
        return None if self.no_split else self.split
