import grimp, sys, itertools
g = grimp.build_graph("solver", "relight_app")
mods = sorted(g.modules)
# strongly connected components among modules (module-level edges only)
import collections
adj = {m: set(g.find_modules_directly_imported_by(m)) & set(mods) for m in mods}
# Tarjan
index = {}; low = {}; st = []; on = set(); sccs = []; i = [0]
sys.setrecursionlimit(10000)
def sc(v):
    index[v] = low[v] = i[0]; i[0] += 1; st.append(v); on.add(v)
    for w in adj[v]:
        if w not in index: sc(w); low[v] = min(low[v], low[w])
        elif w in on: low[v] = min(low[v], index[w])
    if low[v] == index[v]:
        comp = []
        while True:
            w = st.pop(); on.discard(w); comp.append(w)
            if w == v: break
        if len(comp) > 1: sccs.append(sorted(comp))
for m in mods:
    if m not in index: sc(m)
print("modules", len(mods), "import edges", sum(len(v) for v in adj.values()))
print("cycles (SCCs > 1):", len(sccs))
for c in sccs: print("  ", c)
# private names imported across modules
import ast, pathlib
priv = 0
for f in list(pathlib.Path("solver").rglob("*.py")) + list(pathlib.Path("relight_app").rglob("*.py")):
    t = ast.parse(f.read_text())
    for n in ast.walk(t):
        if isinstance(n, ast.ImportFrom):
            for a in n.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    priv += 1; print("  private:", f, n.module, a.name)
print("private imports", priv)
inner = 0
for f in list(pathlib.Path("solver").rglob("*.py")) + list(pathlib.Path("relight_app").rglob("*.py")):
    t = ast.parse(f.read_text())
    for n in ast.walk(t):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for m in ast.walk(n):
                if isinstance(m, (ast.Import, ast.ImportFrom)): inner += 1
print("imports inside functions", inner)
