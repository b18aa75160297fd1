"""The options of ``synth pandaset``, declared once (``sgpred.options.option``): the command's flags,
their help and ``[default: ...]`` and ``api.synth("pandaset", ...)``'s keywords come from these fields.
Kept apart from ``sgpred.synth.pandaset`` (numpy, pandas) so that ``sgpred --help`` reads them cheaply;
that module's ``StageOptions`` adds the generator's config to them."""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.options import OPTIONS_PANEL, option, validate_options
from sgpred.synth.interaction_options import SEED_HELP


@dataclass(frozen=True)
class SynthOptions:
    """The options of ``synth pandaset`` (``sgpred.api.synth("pandaset", ...)``), checked on creation.

    ``frames`` per sequence (10 Hz); ``objects`` physical objects per sequence (None: about 32, from
    ``density``, which scales the default mix; duplicates come on top); ``sequences`` to write (their
    seeds differ); ``gzip``: ``NN.pkl.gz`` like the release, else ``NN.pkl``.
    """

    seed: int = option(0, SEED_HELP, default_text="", panel=OPTIONS_PANEL)  # the command: the global --seed
    frames: int = option(80, "Frames per sequence (10 Hz).", minimum=2, click_range=True, panel=OPTIONS_PANEL)
    objects: int | None = option(
        None,
        "Physical objects per sequence (default ~32; duplicates extra).",
        minimum=0,
        click_range=True,
        panel=OPTIONS_PANEL,
    )
    density: float = option(
        1.0, "Scale the default object mix.", minimum=0.0, click_range=True, panel=OPTIONS_PANEL
    )
    sequences: int = option(
        1, "How many sequences (seeds differ).", minimum=1, click_range=True, panel=OPTIONS_PANEL
    )
    gzip: bool = option(True, "Write NN.pkl instead of NN.pkl.gz.", panel=OPTIONS_PANEL)  # flag --no-gzip

    def __post_init__(self) -> None:
        """The one check of every option (its declaration's); ``density`` becomes a float."""
        validate_options(self)
        object.__setattr__(self, "density", float(self.density))
