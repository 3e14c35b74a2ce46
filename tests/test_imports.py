"""The package's rooms import one way: no cycle among salctl's modules (imports inside
functions counted), no module takes another's underscore name, and the environments know
nothing of the learner. Read from the source with `ast`, so the rule holds for code no test
runs."""

from __future__ import annotations

import ast
from pathlib import Path

import salctl

ROOT = Path(salctl.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


MODULES = _modules()


def _imports(name: str) -> list[tuple[str, str | None]]:
    """(module imported, name taken from it or None) for every import in ``name``'s source."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*pkg, base] if base else pkg)
            out += [(base, a.name) for a in node.names]
    return out


def _target(base: str, taken: str | None) -> str | None:
    """The salctl module an import reaches (a name that is a module counts as that module)."""
    if taken and f"{base}.{taken}" in MODULES:
        return f"{base}.{taken}"
    while base and base not in MODULES:
        base = base.rpartition(".")[0]
    return base or None


def graph() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for base, taken in _imports(m):
            if base.split(".")[0] != "salctl":
                continue
            t = _target(base, taken)
            if t is not None and t != m:
                g[m].add(t)
                # Importing salctl.a.b runs salctl/a/__init__.py first.
                parent = t.rpartition(".")[0]
                while parent and parent != m and not m.startswith(parent + "."):
                    g[m].add(parent)
                    parent = parent.rpartition(".")[0]
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_salctl_modules():
    assert _cycles(graph()) == []


def test_no_module_takes_another_modules_underscore_name():
    taken = [(m, base, name) for m in MODULES for base, name in _imports(m)
             if base.startswith("salctl") and name and name.startswith("_")
             and not name.startswith("__") and _target(base, name) != m]
    assert taken == []


def test_the_environments_import_nothing_of_the_learner():
    above = ("salctl.sac", "salctl.networks", "salctl.evaluation", "salctl.training",
             "salctl.decoupled", "salctl.infer", "salctl.launch")
    g = graph()
    reached = {m: sorted(t for t in g[m] if t.startswith(above))
               for m in g if m.startswith("salctl.envs")}
    assert {m: t for m, t in reached.items() if t} == {}


SINKS = ("salctl.render", "salctl.tensorboard", "salctl.affinity", "salctl.observers",
         "salctl.db", "salctl.launch", "salctl.cli")
"""What the training loop must not import: the files and views a run writes beside its
records (given to it as epoch observers and callbacks), and the layers above it."""


def test_the_training_loop_imports_no_sink():
    """Neither in its source (imports inside functions counted) nor at run time: the TAG
    measurement is the gradient steps' (`salctl.updates`), its files an observer's."""
    import subprocess
    import sys

    reached = sorted(t for t in graph()["salctl.training"] if t.startswith(SINKS))
    assert reached == []
    code = ("import sys, salctl.training; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('salctl'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.split()
    assert "salctl.training" in loaded
    assert [m for m in loaded if m.startswith(SINKS)] == []


UPPER = ("salctl.cli", "salctl.launch", "salctl.training")
"""The floors that drive a run: what imports them is above them."""
DRIVERS = ("salctl.cli", "salctl.launch", "salctl.sweep", "salctl.studies", "salctl.infer.auto",
           "salctl.__main__", "salctl")
"""The modules that may import the upper floors: the CLI, run orchestration (launch, sweeps,
studies) and the calibration run of ``--alignment auto``."""


def test_no_lower_module_imports_the_cli_launch_or_training():
    g = graph()
    up = {m: sorted(t for t in g[m] if t.startswith(UPPER) and not t.startswith(m))
          for m in g if not (m == "salctl" or m.startswith(DRIVERS))}
    assert {m: t for m, t in up.items() if t} == {}


def floors(g: dict[str, set[str]]) -> dict[str, int]:
    """Each module's floor: 0 for a module that imports no other salctl module, else one above
    the highest module it imports; the modules of a cycle share one floor (it holds them all)."""
    comp = {m: m for m in g}
    for c in _cycles(g):
        for m in c:
            comp[m] = c[0]
    memo: dict[str, int] = {}

    def floor(c: str, seen: frozenset = frozenset()) -> int:
        if c not in memo:
            deps = {comp[t] for m in g if comp[m] == c for t in g[m]} - {c}
            memo[c] = 1 + max((floor(d, seen | {c}) for d in deps), default=-1)
        return memo[c]

    return {m: floor(comp[m]) for m in g}


def test_floors_put_a_module_above_what_it_imports():
    f = floors({"a": {"b"}, "b": {"c"}, "c": set(), "d": {"e"}, "e": {"d", "c"}})
    assert f == {"c": 0, "b": 1, "a": 2, "d": 1, "e": 1}
    g = graph()
    f = floors(g)
    assert all(f[m] > f[t] for m in g for t in g[m])


if __name__ == "__main__":  # print the floors, top first: python tests/test_imports.py
    g = graph()
    f = floors(g)
    cyc = _cycles(g)
    print(f"{len(g)} modules, {max(f.values()) + 1} floors, "
          f"{len(cyc)} cycle(s) holding {sum(map(len, cyc))} modules")
    for level in sorted(set(f.values()), reverse=True):
        print(f"{level:2d}: " + " ".join(sorted(m.removeprefix('salctl.') for m in f if f[m] == level)))
