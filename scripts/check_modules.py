#!/usr/bin/env python3
"""The module map of each crate, and the rules the layout keeps.

    python3 scripts/check_modules.py [--graph]

For every crate (src/, components/src/, systems/src/) it reads each file's
`use` trees and `crate::…`/`super::…` paths (outside its `#[cfg(test)]`
module: tests may reach anywhere), resolves each to the module file that
defines it, and checks:

- no import cycle at any level of the module tree: between the crate's
  top-level modules ("rooms": a file or folder under the crate root), and
  between the files and folders inside each folder, its own `mod.rs`
  among them. A `mod.rs` that declares a child (`mod child;`) does not
  import it; one that re-exports it (`pub use child::X`) or uses its items
  does, so a child that uses its parent's items closes a loop, and so do
  two sibling folders whose files import each other's;
- no file outside tests/ longer than 600 lines.

It prints one line per room with its imports and exits 1 if a rule fails.
`--graph` prints every file-level edge; `--self-test` checks the checker on
small trees that hold each kind of loop.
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


def references(path, me, mods):
    """Module paths a file refers to, absolute within its crate, each with
    whether it is a `pub use` (a re-export)."""
    text = without_tests(open(path, encoding="utf-8").read())
    text = re.sub(r"//[^\n]*", "", text)
    # A module's children, which its own code may name without a prefix.
    children = {m[len(me)] for m in mods if len(m) == len(me) + 1 and m[: len(me)] == me}
    if not path.endswith(("mod.rs", "lib.rs", "main.rs")):
        children = set()
    refs = []
    for m in re.finditer(r"\b(pub(?:\([a-z]+\))?\s+)?use\s+([^;]+);", text):
        for p in use_paths(m.group(2)):
            refs.append((p, bool(m.group(1))))
    for m in re.finditer(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)", text):
        refs.append(((m.group(1),) + tuple(m.group(2).split("::")[1:]), False))
    # Paths in the code (not in `use` items, read above) that start with a
    # child's name.
    code = re.sub(r"\buse\s+[^;]+;", "", text)
    for c in sorted(children):
        for m in re.finditer(r"(?<![:\w])" + re.escape(c) + r"((?:::[A-Za-z_][A-Za-z0-9_]*)+)", code):
            refs.append((("self", c) + tuple(m.group(1).split("::")[1:]), False))
    out = []
    # A file's own module for `super` is its parent: for mod.rs files the
    # module path is the folder, whose parent is one up.
    for r, reexport in refs:
        r = [x.split(" as ")[0].strip() for x in r]
        if not r:
            continue
        if r[0] in children:
            r = ["self"] + r
        if r[0] == "crate":
            out.append((tuple(r[1:]), reexport))
        elif r[0] == "super":
            base = list(me[:-1])
            rest = r[1:]
            while rest and rest[0] == "super":
                base = base[:-1]
                rest = rest[1:]
            out.append((tuple(base + rest), reexport))
        elif r[0] == "self":
            out.append((tuple(list(me) + r[1:]), reexport))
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


def level_cycles(file_edges, mods):
    """Import cycles at every level of the module tree: between the rooms
    (top-level modules), and between the files and folders inside each
    folder, its own mod.rs among them (a folder whose files import each
    other's in a loop is a loop, whichever files do it)."""
    depth = max((len(m) for m in mods), default=0)
    found = []
    for k in range(1, depth + 1):
        edges = defaultdict(set)
        for a, bs in file_edges.items():
            for b in bs:
                if len(a) < k - 1 or len(b) < k - 1 or a[: k - 1] != b[: k - 1]:
                    continue
                na = a[:k] if len(a) >= k else a
                nb = b[:k] if len(b) >= k else b
                if na != nb and (k > 1 or (na != () and nb != ())):
                    edges[na].add(nb)
        for c in cycles(edges):
            found.append((k, c))
    return found


def analyse(crate):
    """A crate's rooms (top-level modules), the arrows between them, every
    file-level edge, and the import cycles at each level of its tree."""
    mods = modules(crate)
    file_edges = defaultdict(set)
    for me, path in mods.items():
        for r, _reexport in references(path, me, mods):
            target = resolve(r, mods)
            # A file's reference to itself is not an import. A parent's
            # `mod child;` is not either, but its `pub use child::X` and
            # its uses of a child's items are: a child that uses its
            # parent's items then closes a loop.
            if target == me:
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
    return rooms, room_names, file_edges, level_cycles(file_edges, mods)


def describe(found):
    out = []
    for k, c in found:
        where = "rooms" if k == 1 else "modules of " + name(c[0][: k - 1])
        out.append(f"CYCLE between {where}: {' ↔ '.join(name(x) for x in c)}")
    return out


def self_test():
    """The checker on small trees: each kind of loop found, none invented."""
    import tempfile

    cases = {
        # A parent re-exports its child, which uses the parent's item.
        "re-export": ({"lib.rs": "pub mod a;", "a/mod.rs": "mod b;\npub use b::B;\npub struct A;",
                       "a/b.rs": "use super::A;\npub struct B(A);"}, ["a ↔ a::b"]),
        # A parent calls its child, which uses the parent's type.
        "parent-uses-child": ({"lib.rs": "pub mod run;", "run/mod.rs": "pub mod report;\npub struct Search;\nfn f() { report::make(); }",
                               "run/report.rs": "use super::Search;\npub fn make() {}"}, ["run ↔ run::report"]),
        # Two sibling folders whose files import each other's, no file loop.
        "folders": ({"lib.rs": "pub mod m;", "m/mod.rs": "pub mod x;\npub mod y;",
                     "m/x/mod.rs": "pub mod p;\npub mod s;", "m/y/mod.rs": "pub mod q;\npub mod r;",
                     "m/x/p.rs": "use crate::m::y::q::Q;", "m/x/s.rs": "pub struct S;",
                     "m/y/q.rs": "pub struct Q;", "m/y/r.rs": "use crate::m::x::s::S;"}, ["m::x ↔ m::y"]),
        # No loop: a parent that declares and re-exports a child that uses
        # only its siblings.
        "none": ({"lib.rs": "pub mod a;", "a/mod.rs": "mod b;\nmod c;\npub use b::B;",
                  "a/b.rs": "use super::c::C;\npub struct B(C);", "a/c.rs": "pub struct C;"}, []),
    }
    failed = False
    for case, (files, want) in cases.items():
        with tempfile.TemporaryDirectory() as d:
            for f, text in files.items():
                os.makedirs(os.path.dirname(os.path.join(d, f)), exist_ok=True)
                with open(os.path.join(d, f), "w") as out:
                    out.write(text + "\n")
            found = [" ↔ ".join(name(x) for x in c) for _, c in analyse(d)[3]]
            if sorted(found) != sorted(want):
                print(f"self-test {case}: found {found}, expected {want}")
                failed = True
    print("self-test: ok" if not failed else "self-test: FAILED")
    return 1 if failed else 0


def main():
    if "--self-test" in sys.argv:
        return self_test()
    graph = "--graph" in sys.argv
    failed = False
    for crate in CRATES:
        rooms, room_names, file_edges, found = analyse(crate)
        arrows = sum(len(v) for v in rooms.values())
        print(f"{crate}: {len(room_names)} rooms, {arrows} arrows between them")
        for r in room_names:
            print(f"  {name(r):<12} → {', '.join(name(x) for x in sorted(rooms[r])) or '-'}")
        for line in describe(found):
            print(f"  {line}")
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
