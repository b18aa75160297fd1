"""Physical bounds on converted rows: a row whose position, velocity or size is not finite or beyond
these is not a measurement of traffic (a corrupt file, an export bug) and is dropped by ``convert``,
counted by reason per file, like a NaN row.

The bounds are far from any real value, so that no real recording loses a row (INTERACTION here: x and y
within 900-1090 m, speeds up to 19 m/s, lengths 2.6-12.2 m, widths 1.3-2.6 m), and close enough that
nothing downstream overflows: squared distances of positions within 1e7 m are exact enough in float64 and
finite, unlike ``x = 1e308``.

- position: ``|x| <= MAX_ABS_POSITION`` and ``|y| <= MAX_ABS_POSITION`` (1e7 m: 10,000 km, the range of
  UTM northings);
- velocity: ``hypot(vx, vy) <= MAX_SPEED`` (150 m/s = 540 km/h);
- size, where given (INTERACTION pedestrians have none): ``0 < length <= MAX_SIZE`` and the same for width
  (50 m: longer than any road vehicle, articulated buses and road trains included).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

MAX_ABS_POSITION = 1e7  # m
MAX_SPEED = 150.0  # m/s
MAX_SIZE = 50.0  # m

# Reason names shared by the adapters (the values stored in the manifests' drop counts).
POSITION_OUT_OF_RANGE = "position_out_of_range"
VELOCITY_OUT_OF_RANGE = "velocity_out_of_range"
BAD_SIZE = "bad_size"


def position_in_range(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N,) bool: both coordinates within MAX_ABS_POSITION (False for NaN)."""
    with np.errstate(invalid="ignore"):
        return (np.abs(x) <= MAX_ABS_POSITION) & (np.abs(y) <= MAX_ABS_POSITION)


def speed_in_range(vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """(N,) bool: the speed ``hypot(vx, vy)`` is at most MAX_SPEED (False for NaN)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.hypot(vx, vy) <= MAX_SPEED


def size_ok(size: np.ndarray) -> np.ndarray:
    """(N,) bool: a length or width that is unknown (NaN: not given) or in (0, MAX_SIZE]."""
    with np.errstate(invalid="ignore"):
        return np.isnan(size) | ((size > 0) & (size <= MAX_SIZE))


@dataclass
class DropTally:
    """Rows dropped, by reason, and where the first of each reason was (``"file row 3"``)."""

    counts: Counter[str] = field(default_factory=Counter)
    first: dict[str, str] = field(default_factory=dict)

    def add(self, reason: str, n: int, where: str) -> None:
        if n:
            self.counts[reason] += n
            self.first.setdefault(reason, where)

    def warnings(self, what: str = "row") -> list[str]:
        """One line per reason: ``dropped N row(s): reason (first at where)``."""
        return [
            f"dropped {self.counts[reason]} {what}(s): {reason} (first at {where})"
            for reason, where in sorted(self.first.items())
        ]
