"""Reproduce the paper's Tables 2 and 3 and figure 3(b); see eigengrad.reproduce.

    python benchmarks/reproduce_paper.py --seeds 3 --markdown benchmarks/results_paper.md
"""

import sys

from eigengrad.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
