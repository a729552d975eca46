"""Argument checks shared by collection, import and clip replay: refuse, before any work, what cannot train.

Why up front: a collection takes hours; an argument that yields an untrainable dataset (``max_steps=-1``
gave 2 frames and no action, marked COMPLETE; ``resolution=0`` gave pixels ``[201, 0, 0, 3]``) or that
fails deep inside a library (``episodes_per_shard=0``: ``range() arg 3 must not be zero``;
``batch_size=0``: ``ZeroDivisionError``) must fail at the call, with a message naming the argument.
"""

from __future__ import annotations

from typing import Any

from ..validation import as_int

__all__ = ["MIN_RESOLUTION", "check_int", "check_resolution"]

# Smallest image side a dataset may be collected / imported at. 16 px: a ViT with the paper's 14 px
# patches needs at least one whole patch (14), and 16 is the smallest side the tests collect at (the fake
# env). The smoke preset trains at 32, the cpu preset at 64. Cube accepted 3 before this check.
MIN_RESOLUTION = 16


def check_int(name: str, value: Any, minimum: int | None = None, *, allow_none: bool = False) -> int | None:
    """``value`` as an ``int`` (Python or numpy integer, not bool / float), at least ``minimum``.

    :func:`aniso_rl.validation.as_int`, with ``None`` allowed on request.

    Raises:
        TypeError: not an integer (e.g. ``episodes=2.5``; ``2.0`` is refused too: a float count is a bug).
        ValueError: below ``minimum``.

    Examples:
        >>> check_int("episodes", 3, 1)
        3
        >>> check_int("episodes", 2.5, 1)
        Traceback (most recent call last):
        ...
        TypeError: episodes must be an integer, got 2.5 (float)
    """
    if value is None and allow_none:
        return None
    return as_int(name, value, low=minimum)


def check_resolution(name: str, value: Any, *, allow_none: bool = False) -> int | None:
    """An image side for a stored dataset: an integer >= :data:`MIN_RESOLUTION`.

    Examples:
        >>> check_resolution("resolution", 3)
        Traceback (most recent call last):
        ...
        ValueError: resolution must be >= 16 pixels (MIN_RESOLUTION), got 3
    """
    value = check_int(name, value, allow_none=allow_none)
    if value is not None and value < MIN_RESOLUTION:
        raise ValueError(f"{name} must be >= {MIN_RESOLUTION} pixels (MIN_RESOLUTION), got {value}")
    return value
