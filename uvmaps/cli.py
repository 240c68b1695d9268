"""The shape every command's ``main`` shares: parse one typed config with tyro, run it, print
one line; a known error becomes one ``<command>: error: ...`` line on stderr and exit code 2
(no traceback)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["cli_main"]


def cli_main(
    name: str,
    config_type: type,
    run: Callable[[Any], Any],
    report: Callable[[Any, Any], str],
    errors: tuple[type[BaseException], ...],
    argv: list[str] | None = None,
    description: str | None = None,
) -> int:
    """Parse ``argv`` into ``config_type``, call ``run(cfg)``, print ``name: report(cfg,
    result)``; return 0, or 2 after printing the message of one of ``errors``."""
    import tyro

    cfg = tyro.cli(config_type, args=argv, description=description)
    try:
        result = run(cfg)
    except errors as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    print(f"{name}: {report(cfg, result)}")
    return 0
