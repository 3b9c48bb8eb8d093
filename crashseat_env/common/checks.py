"""Small shared input checks: a value is a finite number in range, or a ``ValueError`` names it."""
from __future__ import annotations

import math


def finite_number(name: str, value, *, strictly_positive: bool = False, non_negative: bool = False) -> float:
    """``float(value)``, or a ``ValueError`` naming ``name`` and the value."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if strictly_positive and x <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    if non_negative and x < 0.0:
        raise ValueError(f"{name} must be non-negative and finite, got {value!r}")
    return x


def did_you_mean(given, names) -> str:
    """``" (did you mean 'x'?)"`` for the name of ``names`` closest to ``given`` (case aside), or ``""``."""
    import difflib

    if not isinstance(given, str) or not given.strip():
        return ""
    lower = {str(n).lower(): str(n) for n in names}
    close = difflib.get_close_matches(given.strip().lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[close[0]]!r}?)" if close else ""
