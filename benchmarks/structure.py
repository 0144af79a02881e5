"""Benchmark: the shape of the code (issue 20) -- import circles, private names imported across modules,
imports inside functions, and lines (all, and code without docstrings, comments and blank lines).

The import graph is grimp's (the graph import-linter checks), over ``solver`` and ``relight_app``; a circle is
a strongly connected component of more than one module. Run it on any checkout::

    python benchmarks/structure.py                    # this checkout, writes benchmarks/results/structure.json
    python benchmarks/structure.py --root ../other    # another checkout (a git worktree), printed only
"""

from __future__ import annotations

import argparse
import ast
import io
import json
import sys
import tokenize
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solver", "relight_app")


def circles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    mods = sorted(graph.modules)
    adj = {m: sorted(set(graph.find_modules_directly_imported_by(m)) & set(mods)) for m in mods}
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in mods:
        if root in index:
            continue
        work = [(root, iter(adj[root]))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(adj[w])))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def code_lines(src: str) -> int:
    """Lines holding code: not blank, not only a comment, not inside a docstring."""
    tree = ast.parse(src)
    doc = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                doc.update(range(first.lineno, first.end_lineno + 1))
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type not in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                            tokenize.ENDMARKER):
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return len(lines - doc)


def measure(root: Path) -> dict:
    sys.path.insert(0, str(root))
    graph = grimp.build_graph(*PACKAGES)
    files = sorted(p for pkg in PACKAGES for p in (root / pkg).rglob("*.py"))
    private, inner, total, code, largest = [], 0, 0, 0, []
    for f in files:
        src = f.read_text()
        tree = ast.parse(src)
        n_lines = src.count("\n")
        total += n_lines
        code += code_lines(src)
        largest.append((n_lines, str(f.relative_to(root))))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        private.append(f"{f.relative_to(root)}: from {'.' * node.level}{node.module or ''} import {a.name}")
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inner += sum(isinstance(m, (ast.Import, ast.ImportFrom)) for m in ast.walk(node))
    return {"modules": len(graph.modules), "circles": circles(graph), "private_imports": private,
            "imports_inside_functions": inner, "lines": total, "code_lines": code,
            "largest_files": [{"file": f, "lines": n} for n, f in sorted(largest, reverse=True)[:8]]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default=str(ROOT), help="the checkout to measure (default: this one)")
    args = p.parse_args(argv)
    root = Path(args.root).resolve()
    r = measure(root)
    print(f"{r['modules']} modules, {len(r['circles'])} import circles, {len(r['private_imports'])} private "
          f"names imported across modules, {r['imports_inside_functions']} imports inside functions, "
          f"{r['lines']} lines ({r['code_lines']} of code)")
    for c in r["circles"]:
        print("  circle:", " <-> ".join(c))
    for line in r["private_imports"]:
        print("  private:", line)
    for f in r["largest_files"]:
        print(f"  {f['lines']:5d}  {f['file']}")
    if root == ROOT:
        out = ROOT / "benchmarks" / "results" / "structure.json"
        out.write_text(json.dumps(r, indent=1) + "\n")
        print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
