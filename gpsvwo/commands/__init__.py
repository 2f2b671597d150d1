"""The ``gpsvwo`` subcommands: one module each, parsing and printing over library functions.

``gpsvwo.cli`` builds the parser from them. Nothing below the CLI layer imports this package
(the import contracts in pyproject.toml).
"""

from __future__ import annotations

import argparse


def add_reading_options(parser: argparse.ArgumentParser) -> None:
    """``--strict`` and ``--no-progress``, as the commands that read a data set offer them."""
    parser.add_argument("--strict", action="store_true",
                        help="stop at the first malformed record instead of skipping it")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
