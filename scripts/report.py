"""Write the benchmark report of a results database: DIR/index.html, DIR/report.md and the figures.

    python scripts/report.py results.db --out report/
"""

import sys

from _signals import interrupt_at_once

interrupt_at_once("report.py", __name__)  # a Ctrl-C while mjredund loads: one line too

from mjredund.commands import run_tool  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_tool("report"))
