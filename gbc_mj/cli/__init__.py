"""The ``gbc-mj`` command line: thin wrappers over library functions (``gbc-mj COMMAND --help`` for each).

Each sub-module ``robot``, ``motion``, ``train``, ``convert``, ``validate``, ``view`` exposes
``register(subparsers)``; the handler it sets with ``set_defaults(handler=...)`` returns either an exit code or a
JSON-serialisable object. With ``--json`` that object is printed as the single JSON document on stdout; without
it the handler prints a human summary to stderr/stdout itself (via ``emit``).

Exit codes: 0 done, 2 bad usage or bad input (GbcError: one line on stderr naming the file), 1 internal fault,
3 ``validate --strict`` found an infeasible clip.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
from typing import Any

import numpy as np

from gbc_mj.errors import GbcError

_LOG = logging.getLogger("gbc_mj")
_COMMAND_MODULES = ("robot", "motion", "train", "convert", "validate", "view", "export")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on bad usage, matching the contract
        self.print_usage(sys.stderr)
        print(f"gbc-mj: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gbc-mj", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _COMMAND_MODULES:
        importlib.import_module(f"gbc_mj.cli.{name}").register(sub)
    return parser


def emit(args: argparse.Namespace, result: Any, human: str | None = None) -> None:
    """Print ``result`` as the one JSON document when ``--json`` is set, else the human text."""
    if getattr(args, "json", False):
        json.dump(result, sys.stdout, indent=2, sort_keys=False, default=_json_default)
        sys.stdout.write("\n")
    elif human is not None:
        print(human)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        code = args.handler(args)
    except GbcError as exc:
        print(f"gbc-mj: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gbc-mj: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (`gbc-mj ... | head`): not a fault of ours
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the flush at interpreter exit
        except OSError:
            pass
        return 0
    except Exception as exc:  # an internal fault: exit 1, with the traceback at debug level
        _LOG.debug("internal error", exc_info=True)
        print(f"gbc-mj: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return int(code or 0)


if __name__ == "__main__":
    raise SystemExit(main())
