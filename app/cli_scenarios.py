"""``walkassist scenarios``: list the named scenarios, one line each."""

from __future__ import annotations

import argparse

from .scenarios import SCENARIOS

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No options."""


def main(args: argparse.Namespace) -> int:
    """Print ``name  description`` per scenario."""
    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        print(f"{name:<{width}}  {sc.description}")
    return 0
