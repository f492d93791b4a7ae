"""Reproduce the paper's Tables 2 and 3 and figure 3(b); see eigengrad.reproduce.

    python benchmarks/reproduce_paper.py --seeds 3 --markdown benchmarks/results_paper.md --section paper

``--section NAME`` (with ``--markdown``) also puts the tables in that marked section of
benchmarks/RESULTS.md.
"""

import argparse
import sys

from report import update_section

from eigengrad.reproduce import main

if __name__ == "__main__":
    wrapper = argparse.ArgumentParser(add_help=False)
    wrapper.add_argument("--section", default=None)
    known, rest = wrapper.parse_known_args()
    status = main(rest)
    if status == 0 and known.section:
        files = argparse.ArgumentParser(add_help=False)
        files.add_argument("--markdown", default=None)
        path = files.parse_known_args(rest)[0].markdown
        if path is None:
            sys.exit("--section needs --markdown (the tables it copies)")
        with open(path) as stream:
            update_section(known.section, stream.read())
    sys.exit(status)
