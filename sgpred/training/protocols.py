"""Training protocols: the paper's, and a fast one that reaches the same accuracy in fewer CPU-seconds.

``paper`` (Zipfl et al.): Adam at ``lr``, ReduceLROnPlateau(``lr_factor``, ``lr_patience``) on the
validation L1 after every epoch, early stop after ``patience`` epochs without improvement, at most
``epochs`` (200).

``fast``: Adam under a one-cycle schedule stepped after every batch (Smith & Topin 2019, as
torch.optim.lr_scheduler.OneCycleLR): the rate warms up from ``lr / 25`` to the peak ``lr`` over the
first ``FAST_WARMUP`` of the steps, then anneals along a cosine to ``lr / 1e4`` at the last step of the
``epochs`` budget. The budget is fixed (the schedule needs its end), so there is no plateau rule and no
early stop; the best epoch by validation L1 is kept, as with the paper's protocol. Where not given,
``--epochs`` and ``--lr`` take the model's preset (``fast_preset``: its registry entry's
``fast_epochs`` and ``fast_lr``); given, they are the budget and the peak. docs/training.md
("Protocols") has the measurements behind the presets.

``--history-warmup W`` (fast, recurrent models): over the first W of the budget, training samples are cut
to their latest ``history_length`` scenes, growing from one to all of ``--seq``. An epoch's cost grows
with the scenes per sample (the LSTM's updates and the frames convolved), so the warm-up epochs, at a
high rate where the model learns what one scene tells, cost less; validation always sees the whole
history.

``fast`` also backpropagates through cheaper kernels (``configure_backward``: the same gradient to
rounding): the recurrent model's LSTM through sgpred.models.packed_lstm.truncated_packed_lstm, which
holds the input projection and sums its gradient block by block, and narrow inputs' weight gradients in
BLAS's faster order. ``--bptt K`` truncates the LSTM's gradient to each participant's last K updates
(the backward pass then does about K / seq of the LSTM's and the projection's work). ``paper`` keeps
autograd's arithmetic, bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

from sgpred.models import get_model

PROTOCOLS = ("paper", "fast")
FAST_WARMUP = 0.3  # share of the steps spent warming up


# The preset's history warm-up applies to samples of at least this many scenes. Measured at scale
# (interaction-full, 28 epochs at 2e-2, three seeds, test L1 with / without W = 0.5): Recurrent15 0.095 /
# (30 epochs, before the fast kernels) 0.094, Recurrent10 0.105 / 0.101, Recurrent5 0.136 / 0.130: it
# saves the most where the history is long and costs accuracy where it is short (docs/training.md).
WARMUP_PRESET_FROM_SEQ = 15


def fast_preset(model: str, seq: int | None = None) -> dict[str, Any]:
    """The options a fast run of ``model`` over ``seq`` scenes takes where the user gave none: its
    registry entry's budget, peak rate and history warm-up (sgpred.models.ModelSpec; the warm-up from
    WARMUP_PRESET_FROM_SEQ scenes on, else 0)."""
    spec = get_model(model)
    long = seq is not None and seq >= WARMUP_PRESET_FROM_SEQ
    warmup = spec.fast_history_warmup if long else 0.0
    return {"epochs": spec.fast_epochs, "lr": spec.fast_lr, "history_warmup": warmup}


def per_batch(protocol: str) -> bool:
    """Whether the protocol's scheduler steps after every batch (else once per epoch, on val L1)."""
    return protocol == "fast"


def make_scheduler(cfg: Any, opt: Any, batches_per_epoch: int) -> Any:
    """The learning-rate scheduler of ``cfg.protocol`` for ``opt``."""
    import torch  # lazy: the config module reads PROTOCOLS without torch

    if cfg.protocol == "fast":
        return torch.optim.lr_scheduler.OneCycleLR(
            opt,
            max_lr=cfg.lr,
            total_steps=max(cfg.epochs * batches_per_epoch, 1),
            pct_start=FAST_WARMUP,
            anneal_strategy="cos",
            cycle_momentum=False,
        )
    return torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="min", factor=cfg.lr_factor, patience=cfg.lr_patience
    )


def history_length(cfg: Any, epoch: int, seq: int) -> int:
    """The scenes per training sample in ``epoch`` (1-based) of a run over ``seq`` scenes: all of them,
    except in a fast run's history warm-up (``cfg.history_warmup`` of its ``cfg.epochs``), where they
    grow linearly from 1 to ``seq`` (reached at the warm-up's last epoch)."""
    warm = cfg.history_warmup * cfg.epochs if cfg.protocol == "fast" else 0.0
    if seq <= 1 or epoch > warm:
        return seq
    return max(1, min(seq, math.ceil(seq * epoch / warm)))


def configure_backward(model: Any, cfg: Any, seq: int) -> None:
    """How ``model`` backpropagates while it trains under ``cfg``: under ``paper`` as autograd does (bit
    for bit); under ``fast`` through the cheaper kernels, the same gradient to rounding: narrow inputs'
    weight gradients in BLAS's faster order (sgpred.models.layers.Linear.fast_backward), and the
    recurrent model's LSTM through truncated_packed_lstm over ``cfg.bptt`` updates, or all ``seq``
    (Recurrent.backprop_window)."""
    if cfg.protocol != "fast":
        return
    from sgpred.models.layers import Linear  # lazy: the config module reads PROTOCOLS without torch

    for module in model.modules():
        if isinstance(module, Linear):
            module.fast_backward = True
        if hasattr(module, "backprop_window"):
            module.backprop_window = cfg.bptt or max(seq, 1)


def stops_early(protocol: str) -> bool:
    """Whether ``patience`` applies (a one-cycle budget runs to its end)."""
    return protocol == "paper"
