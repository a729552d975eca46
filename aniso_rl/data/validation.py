"""The dataset argument checks, re-exported from :mod:`aniso_rl.validation` (their one implementation)
for the code that imports them from here."""

from __future__ import annotations

from ..validation import MIN_RESOLUTION, check_int, check_resolution

__all__ = ["MIN_RESOLUTION", "check_int", "check_resolution"]
