"""``python -m adaptive_rb.montecarlo PRESET ...``: the same as ``adaptive-rb montecarlo``."""
import argparse
import sys

from .._commands import UsageError, allowing
from .cli import _arguments, main

parser = argparse.ArgumentParser(prog="adaptive-rb montecarlo")
_arguments(parser)
args = parser.parse_args()
try:
    with allowing(args):
        code = main(args)
except UsageError as exc:
    print(f"adaptive-rb montecarlo: error: {exc}", file=sys.stderr)
    code = 2
sys.exit(code)
