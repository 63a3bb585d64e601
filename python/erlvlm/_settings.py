"""Keyword settings -> the command line's ``key=value`` overrides (one config mechanism)."""
import json
import numbers

import numpy as np


def _plain(value, key):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    raise TypeError(f"setting {key}: a list may hold numbers, booleans or strings, not {type(value).__name__}")


def format_value(key, value):
    """The text `erlvlm ... key=TEXT` would take for ``value``."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        return json.dumps([_plain(v, key) for v in np.asarray(value, dtype=object).ravel().tolist()])
    raise TypeError(f"setting {key}: expected a bool, number, string or list, not {type(value).__name__}")


def overrides(settings):
    """``{"image_size": 64, "teacher__model": "m"}`` -> ``["image_size=64", "teacher.model=m"]``.

    A double underscore stands for the dot of a nested key, so that nested keys can be keyword
    arguments; a dict may also give the dotted key itself.
    """
    out = []
    for key, value in settings.items():
        if value is None:
            continue
        out.append(f"{key.replace('__', '.')}={format_value(key, value)}")
    return out
