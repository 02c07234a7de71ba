#!/usr/bin/env python3
"""The module map of each crate, and the rules the layout keeps.

    python3 scripts/check_modules.py [--graph]

For every crate (src/, components/src/, systems/src/) it reads each file's
`use` trees and `crate::…`/`super::…` paths (outside its `#[cfg(test)]`
module: tests may reach anywhere), resolves each to the module file that
defines it, and checks:

- no import cycle between the crate's top-level modules ("rooms": a file
  or folder under the crate root), nor between the files of one room (a
  `mod.rs` declaring and re-exporting its children is not an import);
- no file outside tests/ longer than 600 lines.

It prints one line per room with its imports and exits 1 if a rule fails.
`--graph` prints every file-level edge.
"""

import os
import re
import sys
from collections import defaultdict

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
CRATES = ["src", "components/src", "systems/src"]
MAX_LINES = 600
LINE_DIRS = ["src", "components/src", "systems/src", "examples", "benches", "plugins"]


def modules(crate):
    """Module path (tuple) → file, for every .rs file of a crate."""
    out = {}
    base = os.path.join(ROOT, crate)
    for d, _, files in os.walk(base):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(d, f), base)[:-3].split(os.sep)
            if rel[-1] == "mod":
                rel = rel[:-1]
            if rel in (["lib"], ["main"]):
                rel = []
            out[tuple(rel)] = os.path.join(d, f)
    return out


def without_tests(text):
    """The file's text up to its test module."""
    m = re.search(r"#\[cfg\(test\)\]\s*(pub(\(crate\))?\s+)?mod \w+\s*\{", text)
    return text[: m.start()] if m else text


def use_paths(tree, prefix=()):
    """Paths of a `use` tree such as `crate::a::{b::C, d}`."""
    tree = tree.strip()
    depth, parts, cur = 0, [], ""
    i = tree.find("{")
    if i < 0:
        return [prefix + tuple(p.strip() for p in tree.split("::") if p.strip())]
    head = tuple(p.strip() for p in tree[:i].split("::") if p.strip())
    body = tree[i + 1 : tree.rfind("}")]
    for ch in body:
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    out = []
    for p in parts:
        if p.strip():
            out += use_paths(p, prefix + head)
    return out


def references(path, me):
    """Module paths a file refers to, absolute within its crate."""
    text = without_tests(open(path, encoding="utf-8").read())
    text = re.sub(r"//[^\n]*", "", text)
    refs = []
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        refs += use_paths(m.group(1))
    for m in re.finditer(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)", text):
        refs.append((m.group(1),) + tuple(m.group(2).split("::")[1:]))
    out = []
    # A file's own module for `super` is its parent: for mod.rs files the
    # module path is the folder, whose parent is one up.
    for r in refs:
        r = [x.split(" as ")[0].strip() for x in r]
        if not r:
            continue
        if r[0] == "crate":
            out.append(tuple(r[1:]))
        elif r[0] == "super":
            base = list(me[:-1])
            rest = r[1:]
            while rest and rest[0] == "super":
                base = base[:-1]
                rest = rest[1:]
            out.append(tuple(base + rest))
        elif r[0] == "self":
            out.append(tuple(list(me) + r[1:]))
    return out


def resolve(path, mods):
    """The longest module prefix of `path` that is a file."""
    for n in range(len(path), -1, -1):
        if path[:n] in mods:
            return path[:n]
    return ()


def cycles(edges):
    """Strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]
    nodes = set(edges) | {b for bs in edges.values() for b in bs}

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def name(m):
    return "::".join(m) or "(root)"


def main():
    graph = "--graph" in sys.argv
    failed = False
    for crate in CRATES:
        mods = modules(crate)
        file_edges = defaultdict(set)
        for me, path in mods.items():
            for r in references(path, me):
                target = resolve(r, mods)
                # A parent declaring or re-exporting its child is not an
                # import; nor is a file's reference to itself.
                if target == me or target[: len(me)] == me and me != () and path.endswith("mod.rs"):
                    continue
                if me == () and len(target) == 1:
                    continue
                file_edges[me].add(target)
        rooms = defaultdict(set)
        for a, bs in file_edges.items():
            for b in bs:
                ra, rb = a[:1], b[:1]
                if ra != rb and ra != () and rb != ():
                    rooms[ra].add(rb)
        room_names = sorted({m[:1] for m in mods if m})
        arrows = sum(len(v) for v in rooms.values())
        print(f"{crate}: {len(room_names)} rooms, {arrows} arrows between them")
        for r in room_names:
            print(f"  {name(r):<12} → {', '.join(name(x) for x in sorted(rooms[r])) or '-'}")
        room_cycles = cycles(rooms)
        inner = defaultdict(set)
        for a, bs in file_edges.items():
            for b in bs:
                if a[:1] == b[:1] and a != () and b != ():
                    inner[a].add(b)
        file_cycles = cycles(inner)
        for c in room_cycles:
            print(f"  CYCLE between rooms: {' ↔ '.join(name(x) for x in c)}")
            failed = True
        for c in file_cycles:
            print(f"  CYCLE between files: {' ↔ '.join(name(x) for x in c)}")
            failed = True
        if graph:
            for a in sorted(file_edges):
                for b in sorted(file_edges[a]):
                    print(f"    {name(a)} → {name(b)}")
    for d in LINE_DIRS:
        for dd, _, files in os.walk(os.path.join(ROOT, d)):
            if "target" in dd.split(os.sep):
                continue
            for f in files:
                if f.endswith(".rs"):
                    p = os.path.join(dd, f)
                    n = sum(1 for _ in open(p, encoding="utf-8"))
                    if n > MAX_LINES:
                        print(f"TOO LONG: {os.path.relpath(p, ROOT)} has {n} lines (at most {MAX_LINES})")
                        failed = True
    print("modules: ok" if not failed else "modules: FAILED")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
