"""Text from a file, safe to print: control characters escaped, so a name cannot forge a line or
drive the terminal.

A joint name, a preset's ``name`` or ``description``, a body name or an exception message built from
them comes from a file (a URDF, a TOML, a log) and may hold a newline, a carriage return or an ESC
sequence. Every place such text reaches a terminal (the tables, the progress lines, the warnings and
errors of the command line) or a CSV header goes through :func:`printable`::

    >>> printable("elbow\\n  fake 0.0 ok")
    'elbow\\\\n  fake 0.0 ok'
    >>> printable("\\x1b[2J")
    '\\\\x1b[2J'

The rule is an allow-list: a character is kept when :meth:`str.isprintable` says it is (letters,
digits, punctuation, symbols and the space of every script, so ``"Gelenk °"`` is unchanged); any
other one (C0 and C1 controls, DEL, line and paragraph separators, format characters such as the
bidirectional overrides, unassigned code points) is written as its Python escape (``\\n``, ``\\x1b``,
``\\u202e``). The escaped text is one line; a backslash already in the text is kept as it is
(a Windows path prints unchanged).
"""
from __future__ import annotations

__all__ = ["printable"]

_SHORT = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def printable(text: object) -> str:
    """``str(text)`` with every character :meth:`str.isprintable` rejects written as its escape.

    Parameters
    ----------
    text : object
        Converted with ``str`` first.

    Returns
    -------
    str
        One line: no control, separator or format character is left.
    """
    s = str(text)
    if s.isprintable():
        return s
    out = []
    for c in s:
        if not c.isprintable():
            if c in _SHORT:
                out.append(_SHORT[c])
            else:
                code = ord(c)
                out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000
                           else f"\\U{code:08x}")
        else:
            out.append(c)
    return "".join(out)
