"""The ``gpsvwo`` subcommands: one module each, parsing and printing over library functions.

``gpsvwo.cli`` builds the parser from them. Nothing below the CLI layer imports this package
(the import contracts in pyproject.toml).
"""
