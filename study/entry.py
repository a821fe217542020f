"""The ``idto-study`` console entry point: Ctrl-C while the program is still loading.

Importing the CLI loads Drake, numba and the compiled model (seconds on a busy machine);
a Ctrl-C then would print a KeyboardInterrupt traceback from the middle of an import.
This module imports nothing heavy, so it can turn that into the CLI's one line.
"""
from __future__ import annotations

import sys


def main() -> int:
    from idto_study.runners.engine.threads import pin_threads
    pin_threads()  # before numpy loads: this process plans as its workers do
    try:
        from idto_study.cli import main as cli_main
    except KeyboardInterrupt:
        print("idto-study: interrupted while starting; nothing was run", file=sys.stderr)
        return 130
    return cli_main()
