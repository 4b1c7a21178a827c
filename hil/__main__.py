"""``python -m hil`` and the ``hil`` console script: signals are handled from the first moment.

SIGINT and SIGTERM are turned into an operator stop before anything heavy is imported,
so that a signal at start-up ends ``hil`` with exit status 130 and a message, never a
traceback or -15 (``docs/security.md``, "Signals").
"""

import sys


def _main() -> int:
    from hil.signals import interrupt_on_signals

    try:  # a signal can land the moment its handler is in place, still inside interrupt_on_signals()
        interrupt_on_signals()
        from hil.cli import main

        return main(None)
    except KeyboardInterrupt:  # a stop that landed outside a command's own handling (import, parsing, set-up)
        print("hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(_main())
