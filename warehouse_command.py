"""The ``warehouse`` command's entry point, outside the package on purpose.

A console script imports its target module before it calls anything, and importing
``warehouse`` loads numpy, Gymnasium and PettingZoo (a second or two): a Ctrl-C in that time
used to print the import's traceback. This module imports nothing heavy itself, so the
package's import happens inside :func:`main`, where a Ctrl-C ends like one during a command:
one line, exit status 130.
"""

from __future__ import annotations

import signal
import sys

#: The exit status of a command stopped by Ctrl-C (128 + SIGINT), as warehouse.cli's.
EXIT_INTERRUPTED = 130
#: The exit status of a command stopped by SIGTERM (128 + SIGTERM), as warehouse.cli's.
EXIT_TERMINATED = 143


def main() -> int:
    try:
        from warehouse.cli import main as run
    except KeyboardInterrupt:
        status = EXIT_INTERRUPTED
        print("warehouse: interrupted", file=sys.stderr)
    else:
        status = run()
    if status in (EXIT_INTERRUPTED, EXIT_TERMINATED):  # a second one while exiting: no trace
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
