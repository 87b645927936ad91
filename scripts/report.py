"""Write the benchmark report of a results database: DIR/index.html, DIR/report.md and the figures.

    python scripts/report.py results.db --out report/
"""

import sys

from mjredund.report_cli import main

if __name__ == "__main__":
    sys.exit(main())
