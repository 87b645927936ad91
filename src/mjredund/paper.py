"""The figures the paper reports for its task: total joint displacement per method (§5, CCP mode) [rad]."""

PAPER_TOTALS = {"gpm-mxdc": 18.2, "gpm-rpf": 15.06, "ejm": 19.3, "ga": 13.49}
