"""The command line: one thin module per command."""

from .cli import main

__all__ = ["main"]
