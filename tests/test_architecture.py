"""The package's layers (docs/architecture.md): no module imports one from a layer above its
own, and no import cycle, counting imports inside functions too."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "animrecon"
# top to bottom; a module may import its own layer's rooms and those below
LAYERS = [
    ("__main__", "cli"),
    ("stages",),
    ("fitting", "synth", "plots", "reports", "evaluation", "segmentation"),
    ("project", "config", "console", "resources", "cluster"),
    ("io",),
    ("models",),
    ("render",),
    ("core",),
    ("errors", "animrecon"),
]
LEVEL = {room: i for i, rooms in enumerate(LAYERS) for room in rooms}


def modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        name = ".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = p
    return out


def imports(path: Path, name: str, known: dict) -> set[str]:
    """The animrecon modules ``path`` imports anywhere in it."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]) if node.level else ""
            mod = ".".join(p for p in (base, node.module or "") if p)
            found |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return {m for m in found if m in known and m != name}


def room(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_every_room_has_a_layer():
    assert {room(m) for m in modules()} <= set(LEVEL), {room(m) for m in modules()} - set(LEVEL)


def test_no_module_imports_from_a_layer_above_its_own():
    known = modules()
    upward = [f"{m} -> {i}" for m, p in known.items() for i in imports(p, m, known) if LEVEL[room(i)] < LEVEL[room(m)]]
    assert not upward, upward


def test_no_import_cycle():
    known = modules()
    graph = {m: imports(p, m, known) for m, p in known.items()}
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(m, path):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n, path + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_every_stage_run_says_what_it_reads_and_writes():
    for p in sorted((PACKAGE / "stages").glob("*.py")):
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.FunctionDef) and node.name == "run":
                doc = ast.get_docstring(node) or ""
                assert "read" in doc.lower() or "write" in doc.lower(), f"{p.name}: run has no docstring of its inputs and outputs"


def test_stages_stay_thin_and_functions_short():
    """A stage module is read -> compute -> write (at most 250 lines); no function outside
    synth/ (scene scripts) runs over 80 lines."""
    long = []
    for name, path in modules().items():
        src = path.read_text()
        if room(name) == "stages" and src.count("\n") > 250:
            long.append(f"{name}: {src.count(chr(10))} lines")
        if room(name) == "synth":
            continue
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 80:
                long.append(f"{name}.{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long, long
