"""Import directions (docs/architecture.md): walk every module's imports and check the rules.

The unit of the graph is a package's subpackage (``autopilot.loop``, ``hil_plant.physics``, ``auv.wire``) or a
top-level module (``autopilot.pipeline``). The rules:

* no cycle between units;
* ``mixers`` uses numpy and the standard library only;
* ``auv`` (what both sides share) imports neither the controller nor the plant;
* ``hil_plant`` never imports ``autopilot``;
* in ``autopilot`` only ``autopilot.sim`` (the offline simulator and the demo, which join the two) imports
  ``hil_plant``;
* ``autopilot.core`` is pure: no clock, socket or wire library, and of the project only itself, ``auv.frames`` and
  ``auv.rigid_body`` (the law's nominal model runs the shared rigid-body code with its own parameters);
* nothing imports ``tools`` or ``tests``;
* every ``from M import name`` names the module that defines ``name`` (no re-exports that hide where it lives).

Each checker is also run on a small graph that breaks it, so the test can fail.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("autopilot", "auv", "hil_plant", "mixers")
PROJECT = PRODUCT + ("tools", "tests")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def _files(*tops: str):
    for top in tops:
        yield from sorted((ROOT / top).rglob("*.py"))


def _imports(path: Path):
    """(module imported, names imported from it or None, line) for every absolute import in ``path``."""
    return _parsed_imports(Path(path))


@functools.lru_cache(maxsize=None)
def _parsed_imports(path: Path) -> tuple:
    """Each file is parsed once per session: the re-export check looks at a module once per import of it."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((a.name, None, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names], node.lineno))
    return tuple(out)


def unit(mod: str) -> str | None:
    """The graph node of module ``mod`` (None outside the product)."""
    parts = mod.split(".")
    if parts[0] not in PRODUCT:
        return None
    return ".".join(parts[:2]) if len(parts) > 1 else parts[0]


def edges_of_tree() -> dict[tuple[str, str], str]:
    """(unit, imported unit) → where (``path:line``), for the product's modules."""
    out: dict[tuple[str, str], str] = {}
    for path in _files(*PRODUCT):
        u = unit(_module_name(path))
        for mod, _, line in _imports(path):
            v = unit(mod)
            if v is not None and v != u:
                out.setdefault((u, v), f"{path.relative_to(ROOT)}:{line}")
    return out


def find_cycle(edges) -> list[str] | None:
    """One cycle of the directed graph ``edges`` (pairs), as a list of nodes ending where it starts, or None."""
    graph: dict[str, list[str]] = {}
    for a, b in edges:
        graph.setdefault(a, []).append(b)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)):
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (c := visit(n)):
            return c
    return None


PURE_BANNED = ("socket", "time", "logging", "threading", "subprocess", "pymavlink", "can", "dronecan")
WIRE_LIBS = ("scipy", "pymavlink", "can", "dronecan", "filterpy")


def forbidden(importer: str, imported: str) -> str | None:
    """Why module ``importer`` may not import module ``imported`` (None when it may)."""
    top_a, top_b = importer.split(".")[0], imported.split(".")[0]
    if top_b in ("tools", "tests") and top_a in PRODUCT:
        return "nothing in the product imports tools or tests"
    if top_a == "mixers" and (top_b in PROJECT and top_b != "mixers" or top_b in WIRE_LIBS):
        return "mixers depends on numpy and the standard library only"
    if top_a == "auv" and top_b in ("autopilot", "hil_plant"):
        return "auv is shared by both sides and imports neither"
    if top_a == "hil_plant" and top_b == "autopilot":
        return "hil_plant never imports the controller"
    if top_a == "autopilot" and top_b == "hil_plant" and not importer.startswith("autopilot.sim."):
        return "only autopilot.sim (the simulator and the demo) joins the controller and the plant"
    if importer.startswith("autopilot.core."):
        if top_b in PURE_BANNED:
            return "autopilot.core is pure (no clock, socket, logging or wire library)"
        if top_b in PROJECT and not imported.startswith(("autopilot.core", "auv.frames", "auv.rigid_body",
                                                         "auv.kernels", "auv.kernel_cache")):
            return ("autopilot.core may import only itself, auv.frames and auv.rigid_body (and their compiled form, "
                    "auv.kernels, with its cache guard)")
    return None


def test_no_cycle_between_units():
    edges = edges_of_tree()
    cycle = find_cycle(edges)
    assert cycle is None, " -> ".join(cycle) + "  (" + ", ".join(
        edges[(a, b)] for a, b in zip(cycle, cycle[1:])) + ")"


def test_the_cycle_finder_finds_a_cycle():
    edges = dict(edges_of_tree())
    assert find_cycle(edges) is None
    edges[("auv.wire", "autopilot.loop")] = "injected"  # the loop imports auv.wire: this closes a cycle
    assert find_cycle(edges) is not None
    assert find_cycle([("a", "b"), ("b", "c"), ("c", "a")]) == ["a", "b", "c", "a"]
    assert find_cycle([("a", "b"), ("b", "c"), ("a", "c")]) is None


def test_import_directions():
    bad = []
    for path in _files(*PRODUCT):
        me = _module_name(path)
        for mod, _, line in _imports(path):
            why = forbidden(me, mod)
            if why:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {mod}: {why}")
    assert not bad, "\n".join(bad)


def test_the_direction_rules_reject_what_they_forbid():
    assert forbidden("hil_plant.physics.dynamics", "autopilot.core.law")
    assert forbidden("auv.config", "hil_plant.physics.build")
    assert forbidden("autopilot.pipeline", "hil_plant.physics.sensors")
    assert forbidden("mixers.allocation", "auv.frames")
    assert forbidden("mixers.allocation", "pymavlink")
    assert forbidden("autopilot.core.law", "time")
    assert forbidden("autopilot.core.law", "autopilot.loop.clock")
    assert forbidden("autopilot.loop.runner", "tools.sim")
    assert forbidden("autopilot.sim.offline", "hil_plant.physics.build") is None
    assert forbidden("autopilot.core.predictor", "auv.frames") is None
    assert forbidden("hil_plant.link.vehicle_link", "auv.wire.mavlink") is None


# ----------------------------------------------------------------- re-exports


@functools.lru_cache(maxsize=None)
def _defined_names(path: Path) -> frozenset[str]:
    """Top-level names a module defines itself (functions, classes, assignments)."""
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
    return frozenset(names)


def _path_of(mod: str) -> Path | None:
    p = ROOT.joinpath(*mod.split("."))
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


def reexported(importer_path: Path) -> list[str]:
    """``from M import name`` in the file where ``name`` is neither defined in M nor a submodule of M, but imported
    there from another project module."""
    out = []
    for mod, names, line in _imports(importer_path):
        if names is None or mod.split(".")[0] not in PRODUCT:
            continue
        src = _path_of(mod)
        if src is None:
            out.append(f"{importer_path.relative_to(ROOT)}:{line}: no module {mod}")
            continue
        defined = _defined_names(src)
        project_imports = {n for m, ns, _ in _imports(src) if ns and m.split(".")[0] in PROJECT for n in ns}
        for n in names:
            if n == "*" or n in defined or _path_of(f"{mod}.{n}") is not None:
                continue
            if n in project_imports:
                out.append(f"{importer_path.relative_to(ROOT)}:{line}: {n} is imported from {mod}, "
                           "which only re-exports it: import it from where it is defined")
    return out


def test_names_are_imported_from_where_they_are_defined():
    bad = [msg for path in _files(*PROJECT) for msg in reexported(path)]
    assert not bad, "\n".join(bad)


def test_the_reexport_check_sees_a_reexport(tmp_path, monkeypatch):
    f = tmp_path / "probe.py"
    # autopilot.pipeline imports ControlPipeline's pieces: StateFilter is defined in autopilot.core.estimator.
    f.write_text("from autopilot.pipeline import StateFilter\nfrom autopilot.core.estimator import StateFilter\n")
    monkeypatch.setattr(Path, "relative_to", lambda self, other: self)
    bad = reexported(f)
    assert len(bad) == 1 and "StateFilter is imported from autopilot.pipeline" in bad[0]
