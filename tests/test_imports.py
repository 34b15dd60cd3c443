"""Import directions (STYLE.md): walk every module's imports and check the rules."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(pkg: str):
    for path in (ROOT / pkg).rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield path, a.name
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                yield path, node.module


def _project(mod: str) -> bool:
    return mod.split(".")[0] in ("autopilot", "hil_plant", "mixers", "tools")


def test_mixers_depend_on_numpy_only():
    for path, mod in _imports("mixers"):
        assert not _project(mod) or mod.startswith("mixers"), f"{path}: imports {mod}"
        assert mod.split(".")[0] not in ("scipy", "pymavlink", "can", "dronecan"), f"{path}: imports {mod}"


def test_core_is_pure():
    banned = ("socket", "time", "logging", "threading", "pymavlink", "can", "dronecan", "hil_plant", "tools")
    for path, mod in _imports("autopilot/core"):
        assert mod.split(".")[0] not in banned, f"{path}: imports {mod}"
        if mod.startswith("autopilot."):
            assert mod.startswith(("autopilot.core", "autopilot.frames")), f"{path}: imports {mod}"


def test_hil_plant_never_imports_the_controller():
    # The CAN channel parser (python-can) and MAVLink signing (key file, pymavlink state) are I/O plumbing, not
    # controller code: the plant opens its bus and signs its link with them.
    allowed = ("autopilot.frames", "autopilot.config", "autopilot.codec", "autopilot.reference",
               "autopilot.io.can_transport", "autopilot.signing")
    for path, mod in _imports("hil_plant"):
        if mod.startswith("autopilot"):
            assert mod.startswith(allowed), f"{path}: imports {mod} (hil_plant may use only {allowed})"


def test_nothing_imports_tools():
    for pkg in ("autopilot", "hil_plant", "mixers"):
        for path, mod in _imports(pkg):
            assert not mod.startswith("tools"), f"{path}: imports {mod}"
