"""``python -m warehouse``: the ``warehouse`` command (a Ctrl-C while it loads: one line, 130)."""

import signal
import sys

from warehouse import _loading

try:
    from .cli import main
except KeyboardInterrupt:  # pragma: no cover - a Ctrl-C in the handler's last instants
    print("warehouse: interrupted", file=sys.stderr)
    sys.exit(130)
finally:
    if _loading.PREVIOUS_INTERRUPT_HANDLER is not None:  # the command handles its own
        signal.signal(signal.SIGINT, _loading.PREVIOUS_INTERRUPT_HANDLER)

sys.exit(main())
