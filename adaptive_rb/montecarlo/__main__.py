"""``python -m adaptive_rb.montecarlo PRESET ...``: the same as ``adaptive-rb montecarlo``."""
import argparse
import sys

from .cli import _arguments, main

parser = argparse.ArgumentParser(prog="adaptive-rb montecarlo")
_arguments(parser)
sys.exit(main(parser.parse_args()))
