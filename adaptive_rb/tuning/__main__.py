"""``python -m adaptive_rb.tuning``: ``adaptive-rb tune`` without the front door."""
import argparse
import sys

from .._commands import add_allow_import, allowing
from .cli import _arguments, main

if __name__ == "__main__":  # pragma: no cover
    parser = argparse.ArgumentParser(prog="adaptive-rb tune")
    _arguments(parser)
    add_allow_import(parser)
    args = parser.parse_args()
    with allowing(args):
        sys.exit(main(args))
