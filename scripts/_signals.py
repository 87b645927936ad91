"""The first thing a tool script does, before it imports mjredund: stdlib only, so that it is in place at once."""

import itertools
import os
import signal


def interrupt_at_once(prog: str, module: str) -> None:
    """Until mjredund.cli_support.run_main takes the signals over, a Ctrl-C or SIGTERM ends the process at
    once with ``PROG: interrupted`` and exit 130: while the tool imports, nothing has been written. The
    handler's mark tells run_main that the process is the tool's, which it then ends itself.

    Only in the script run as the program (``module`` is ``__main__``): a sweep's spawned workers import the
    script again, and their signals are the driver's to handle.
    """
    if module != "__main__":
        return
    line = f"{prog}: interrupted\n".encode()
    calls = itertools.count()  # a second signal's handler runs inside the first's: it must not write again

    def interrupted(signum, frame):
        if next(calls):
            return
        os.write(2, line)
        os._exit(130)

    interrupted.mjredund_tool = prog
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)
