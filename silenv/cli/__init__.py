"""The ``silenv`` command line only: it parses, calls the layers and prints; nothing imports it."""

from silenv.cli.commands import main

__all__ = ["main"]
