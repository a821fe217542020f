"""The ``idto-study`` console entry point: the command line parsed before anything loads.

Importing the commands loads Drake, numba and the compiled model (a second or more), so
this module parses first with the parser alone (:mod:`idto_study.cli_args`, no heavy
import): ``--help``, ``--version`` and a bad flag answer in milliseconds. A Ctrl-C while
the commands load becomes the CLI's one line instead of a traceback from an import.
"""
from __future__ import annotations

import sys


def main() -> int:
    from idto_study.cli_args import build_parser, join_vector_options
    argv = sys.argv[1:]
    build_parser().parse_args(join_vector_options(argv))  # exits on --help, --version, a bad flag
    from idto_study.runners.engine.threads import pin_threads
    pin_threads()  # before numpy loads: this process plans as its workers do
    try:
        from idto_study.cli import main as cli_main
    except KeyboardInterrupt:
        print("idto-study: interrupted while starting; nothing was run", file=sys.stderr)
        return 130
    return cli_main(argv)
