"""The command line's options of ``analyze`` and ``submit``, generated from the parameter
table (:data:`service.params.PARAMETERS`): one option per parameter (per member of an
object), checked by the table's one validation as the API checks its ``params``."""

from __future__ import annotations

import argparse
from typing import Any

from analysis.params import Param
from service.params import PARAMETERS, default_words


# --- the command line ----------------------------------------------------------------------
def _cli_rows(p: Param):
    return p.members if p.kind == "object" else (p,)


def add_cli_options(parser: argparse.ArgumentParser, only: tuple[str, ...] | None = None) -> None:
    """One option per parameter (per member of an object), from the table; ``only`` limits
    them to those names. Every option defaults to "not given" (the table's default then
    applies); :func:`cli_values` parses them, :func:`job_params` checks them."""
    for p in PARAMETERS:
        if only is not None and p.name not in only:
            continue
        for row in _cli_rows(p):
            parser.add_argument(
                row.flag,
                dest=row.name,
                default=None,
                metavar=_metavar(row),
                help=f"{row.help}; {row.range_words()}; default {default_words(row)}".replace("%", "%%"),
            )


def _metavar(p: Param) -> str:
    if p.kind == "choice":
        return "|".join(p.choices) if len(p.choices) <= 3 else "NAME"
    return {"int": "N", "number": "X", "heights": "auto|Z0,Z1,...", "xy": "X,Y"}.get(
        p.kind, p.name.split(".")[-1].upper()
    )


def cli_values(args: argparse.Namespace) -> dict[str, Any]:
    """The parameters given on the command line, parsed from their text (not yet checked:
    :func:`job_params` does that, as for the API)."""
    out: dict[str, Any] = {}
    for p in PARAMETERS:
        if p.kind == "object":
            given = {
                m.name.split(".")[-1]: m.from_text(getattr(args, m.name))
                for m in p.members
                if getattr(args, m.name, None) is not None
            }
            if given:
                out[p.name] = given
        elif getattr(args, p.name, None) is not None:
            out[p.name] = p.from_text(getattr(args, p.name))
    return out
