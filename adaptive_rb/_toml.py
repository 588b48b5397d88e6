"""The TOML reader: the standard library's ``tomllib`` (Python ≥ 3.11) or its backport ``tomli`` (3.10)."""
from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover  (Python 3.10: the backport pyproject.toml installs there)
    import tomli as tomllib

__all__ = ["tomllib"]
