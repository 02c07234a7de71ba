#!/usr/bin/env python3
"""Every "DESIGN §N" reference points to a section of docs/design.md.

The code cites the design as "DESIGN §N" (or "§N.M"); the design is
docs/design.md, whose sections are its "## N." headings. This lists each
reference to a section that does not exist, with its file and line, and
exits 1 if there is one. It reads the files git tracks, and the untracked
ones it does not ignore, so a new file is checked before it is committed.
"""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DESIGN = ROOT / "docs" / "design.md"
REFERENCE = re.compile(r"DESIGN §(\d+)(?:\.(\d+))?")
SECTION = re.compile(r"^## (\d+)\.", re.M)
SUBSECTION = re.compile(r"^### (\d+)\.(\d+)", re.M)
TEXT = {".rs", ".md", ".py", ".sh", ".toml", ".js"}


def files():
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split("\n")
    return [ROOT / f for f in out if f and Path(f).suffix in TEXT and "node_modules" not in f]


def main():
    if not DESIGN.is_file():
        print(f"{DESIGN.relative_to(ROOT)} is missing", file=sys.stderr)
        return 1
    text = DESIGN.read_text()
    sections = {int(n) for n in SECTION.findall(text)}
    subsections = {(int(a), int(b)) for a, b in SUBSECTION.findall(text)}
    missing, seen = [], 0
    for path in files():
        if not path.is_file():
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for m in REFERENCE.finditer(line):
                seen += 1
                n, sub = int(m.group(1)), m.group(2)
                ok = (n, int(sub)) in subsections if sub else n in sections
                if not ok:
                    missing.append(f"{path.relative_to(ROOT)}:{number}: {m.group(0)}")
    for m in missing:
        print(f"no such section in docs/design.md: {m}", file=sys.stderr)
    print(f"design: {seen} references to {len(sections)} sections, {len(missing)} missing")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
