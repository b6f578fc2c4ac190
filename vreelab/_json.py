"""Reading the toolkit's JSON files (camera, session, calibration files): one parse for all.

:func:`parse_json` turns any text or bytes into a JSON value or one ``ValueError`` naming the
file, and the field where there is one: text that is not UTF-8 (a binary file), not JSON,
nested deeper than the parser recurses, an integer of more digits than Python converts, or an
integer too large for a float (``10**400``: every reader takes numbers as floats).
"""

from __future__ import annotations

import json
import sys

#: The largest magnitude a float holds (IEEE 754 double, about 1.8e308).
_FLOAT_MAX = sys.float_info.max


def parse_json(text: str | bytes, source: str, invalid: str = "not valid JSON"):
    """The JSON value in ``text``; a ValueError naming ``source`` for anything else.

    Parameters
    ----------
    text : str or bytes
        The file's content (bytes are decoded as UTF-8).
    source : str
        The file (or field) named in the messages.
    invalid : str
        How the messages call text that does not parse (each file format keeps its wording).

    Raises
    ------
    ValueError
        ``"<source>: <what is wrong>"``, with the field (``cameras[0].K[0][0]``) for a number
        too large for a float.
    """
    if isinstance(text, bytes | bytearray):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise not_text(source, exc) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source}: {invalid} (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise ValueError(f"{source}: {invalid} (nested too deeply)") from None
    except ValueError:  # an integer of more digits than Python converts
        raise ValueError(f"{source}: {invalid} (an integer of more than {sys.get_int_max_str_digits()} "
                         f"digits)") from None
    field = number_too_large(data)
    if field is not None:
        raise ValueError(f"{source}: {field}: a number too large for a float (beyond {_FLOAT_MAX:.3g})")
    field = text_not_unicode(data)
    if field is not None:
        raise ValueError(f"{source}: {field}: not valid Unicode text (a lone surrogate such as \\udcff)")
    return data


def not_text(source: str, exc: UnicodeDecodeError) -> ValueError:
    """The error for a file that is not UTF-8 text (read with ``encoding="utf-8"``)."""
    return ValueError(f"{source}: not UTF-8 text (a binary file? byte {exc.start})")


def number_too_large(data) -> str | None:
    """The path of the first integer beyond the float range, or None."""
    return _first(data, lambda value: isinstance(value, int) and not isinstance(value, bool)
                  and abs(value) > _FLOAT_MAX)


def text_not_unicode(data) -> str | None:
    """The path of the first string (value or key) that is not valid Unicode, or None.

    JSON's ``\\udcff`` escapes name lone surrogates, which no UTF-8 output (a summary, a log,
    a file) can hold.
    """
    return _first(data, lambda value: isinstance(value, str) and not is_unicode(value), keys=True)


def _first(data, wrong, keys: bool = False) -> str | None:
    """The path (``a.b[0]``) of the first value for which ``wrong`` holds (iterative: any depth)."""
    stack = [("", data)]
    while stack:
        where, value = stack.pop()
        if wrong(value):
            return _printable(where or "(top level)")
        if isinstance(value, dict):
            for key, item in reversed(list(value.items())):
                path = f"{where}.{key}" if where else str(key)
                if keys and wrong(key):
                    return _printable(path)
                stack.append((path, item))
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", item) for i, item in reversed(list(enumerate(value))))
    return None


def _printable(path: str) -> str:
    """A field's path for a message: lone surrogates as ``\\udcff``."""
    return path.encode("utf-8", "backslashreplace").decode("utf-8")


def is_unicode(text: str) -> bool:
    """Whether ``text`` can be written as UTF-8 (no lone surrogate)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
