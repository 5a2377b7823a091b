"""One validator per kind of value a user gives silenv: each returns the value in its plain Python form or
raises :class:`~silenv.core.exceptions.OptionError` saying what was expected and what was given.

``what`` names the value as the user knows it (``"run setting 'seed'"``, ``"--frames"``, ``"pso: option
'particles'"``); the message reads "<what> must be <expected>, got <value>". A bool is never a number here
(``True`` is an ``int`` to Python, never a count to a user), complex numbers are refused rather than cut
to their real part, and NaN and infinity are refused wherever a finite number is expected.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any, TypeGuard

import numpy as np

from silenv.core.exceptions import OptionError

__all__ = ["whole", "number", "flag", "mapping", "one_of", "is_whole", "is_number", "is_finite_number", "is_flag"]


def is_whole(value: object) -> TypeGuard[int]:
    """Whether ``value`` is a whole number (Python or numpy integer, not a bool)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def is_number(value: object) -> TypeGuard[float]:
    """Whether ``value`` is a real number (integer or float, Python or numpy, not a bool)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_finite_number(value: object) -> TypeGuard[float]:
    """Whether ``value`` is a real number that is neither NaN nor infinite."""
    return is_number(value) and math.isfinite(float(value))


def _range_text(least: float | None, most: float | None, above: float | None = None) -> str:
    if least is not None and most is not None:
        return f" from {least:g} to {most:g}"
    if above is not None:
        return f" above {above:g}"
    if least is not None:
        return f" of at least {least:g}"
    if most is not None:
        return f" of at most {most:g}"
    return ""


def whole(value: object, what: str, least: int | None = None, most: int | None = None) -> int:
    """``value`` as an ``int`` if it is a whole number within ``[least, most]`` (either may be None)."""
    if not is_whole(value) or (least is not None and value < least) or (most is not None and value > most):
        raise OptionError(f"{what} must be a whole number{_range_text(least, most)}, got {value!r}")
    return int(value)


def number(value: object, what: str, least: float | None = None, most: float | None = None,
           above: float | None = None) -> float:
    """``value`` as a finite ``float`` within ``[least, most]`` and strictly above ``above`` (each optional)."""
    ok = is_finite_number(value)
    if is_finite_number(value):
        x = float(value)
        ok = (least is None or x >= least) and (most is None or x <= most) and (above is None or x > above)
    if not ok:
        rng = _range_text(least, most, above)
        if above is not None and most is not None:
            rng = f" above {above:g} and at most {most:g}"
        raise OptionError(f"{what} must be a finite number{rng}, got {value!r}")
    return float(value)  # type: ignore[arg-type]  # checked finite above


def is_flag(value: object) -> TypeGuard[bool]:
    """Whether ``value`` is True or False (numpy's too)."""
    return isinstance(value, (bool, np.bool_))


def flag(value: object, what: str) -> bool:
    """``value`` if it is True or False (numpy's too)."""
    if not is_flag(value):
        raise OptionError(f"{what} must be true or false, got {value!r}")
    return bool(value)


def mapping(value: object, what: str, json_ready: bool = False) -> dict[str, Any]:
    """``value`` as a ``dict`` if it is a mapping with names (strings) as keys; with ``json_ready``, only if it
    also converts to JSON (to be saved in a run folder). None is an empty mapping."""
    if value is None:
        return {}
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise OptionError(f"{what} must be a mapping (a JSON object) with names as keys, got {value!r:.80}")
    if json_ready:
        try:
            json.dumps(dict(value), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise OptionError(f"{what} must be JSON-serialisable (it is saved with the results): {exc}") from None
    return dict(value)


def one_of(value: object, what: str, choices: Iterable[object]) -> Any:
    """``value`` if it is one of ``choices``."""
    options = list(choices)
    try:
        found = value in options
    except TypeError:  # an unhashable or incomparable value is none of them
        found = False
    if not found:
        raise OptionError(f"{what} must be one of {', '.join(map(str, options))}, got {value!r}")
    return value
