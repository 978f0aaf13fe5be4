#!/usr/bin/env python3
"""Fails when the top-level modules of a Rust crate import each other in a cycle.

A top-level module is `src/NAME.rs` or the folder `src/NAME/`. Module A
depends on module B when code under A names `crate::B` (directly or inside
a `crate::{...}` group). Comments, string literals and everything after the
first `#[cfg(test)]` of a file (unit tests) are not read. The strongly
connected components of that graph with more than one module are the
cycles; they are printed and the exit status is 1.

Usage: tools/module_cycles.py [SRC_DIR]   (default: src)
"""
import os
import re
import sys

NOISE = re.compile(r'//[^\n]*|/\*.*?\*/|"(?:\\.|[^"\\])*"', re.S)
GROUP = re.compile(r"crate::\{([^}]*)\}")
SINGLE = re.compile(r"crate::(\w+)")


def modules(src):
    found = {}
    for folder, _, names in os.walk(src):
        for name in names:
            if not name.endswith(".rs"):
                continue
            path = os.path.join(folder, name)
            top = os.path.relpath(path, src).split(os.sep)[0]
            top = top[:-3] if top.endswith(".rs") else top
            if top not in ("lib", "main"):
                found.setdefault(top, []).append(path)
    return found


def graph(found):
    deps = {m: set() for m in found}
    for m, paths in found.items():
        for path in paths:
            with open(path, encoding="utf-8", errors="replace") as f:
                code = NOISE.sub("", f.read()).split("#[cfg(test)]")[0]
            names = set(SINGLE.findall(code))
            for group in GROUP.findall(code):
                names.update(re.findall(r"(?:^|,)\s*(\w+)", group))
            deps[m].update(n for n in names if n in found and n != m)
    return deps


def cycles(deps):
    """Strongly connected components (iterative Tarjan) of size > 1."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in sorted(deps):
        if root in index:
            continue
        work = [(root, iter(sorted(deps[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        comp.append(top)
                        if top == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(deps[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return out


def main():
    src = sys.argv[1] if len(sys.argv) > 1 else "src"
    found = modules(src)
    found_cycles = cycles(graph(found))
    text = "; ".join(" <-> ".join(c) for c in found_cycles) or "none"
    print(f"{len(found)} modules; cycles: {text}")
    return 1 if found_cycles else 0


if __name__ == "__main__":
    sys.exit(main())
