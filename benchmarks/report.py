"""What a benchmark script does with its tables: print them, keep them in its own results file,
and put them in its own section of ``benchmarks/RESULTS.md``.

A section of RESULTS.md that a script owns lies between two marker lines,
``<!-- results: NAME -->`` and ``<!-- /results: NAME -->``; :func:`update_section` replaces what
is between them and nothing else, so the prose around a table stays as written.
"""

from __future__ import annotations

import os
import re

from eigengrad.fileio import atomic_output

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "RESULTS.md")


def print_table(lines: list[str], markdown: str | None = None, append: bool = True,
                section: str | None = None) -> str:
    """Print a markdown table; append it to (or, with ``append=False``, write it as) the file
    ``markdown`` when one is given, and put it in the section ``section`` of RESULTS.md
    (:func:`update_section`) when one is given. Returns the text."""
    text = "\n".join(lines) + "\n"
    print(text)
    if markdown:
        if append:
            with open(markdown, "a") as stream:
                stream.write(text + "\n")
        else:
            with atomic_output(markdown) as tmp, open(tmp, "w") as stream:
                stream.write(text)
    if section:
        update_section(section, text)
    return text


def update_section(name: str, text: str, results: str = RESULTS) -> None:
    """Replace the section ``name`` of RESULTS.md (between its two marker lines) by ``text``.

    Raises ValueError when the markers are missing or repeated: a script never writes
    anywhere else in the report.
    """
    with open(results) as stream:
        report = stream.read()
    begin, end = f"<!-- results: {name} -->", f"<!-- /results: {name} -->"
    pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
    found = pattern.findall(report)
    if len(found) != 1:
        raise ValueError(f"{results} must hold the markers {begin!r} ... {end!r} exactly once, "
                         f"found {len(found)}")
    updated = pattern.sub(lambda _: f"{begin}\n{text.rstrip()}\n{end}", report)
    with atomic_output(results) as tmp, open(tmp, "w") as stream:
        stream.write(updated)
