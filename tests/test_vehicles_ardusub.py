"""The BlueROV2 vehicle files against ArduSub's AP_Motors6DOF factor tables (docs/ardusub-frames.md).

Oracle: the factor table as copied into docs/ardusub-frames.md (parsed here), against each motor's wrench
column computed in this file from the TOML itself (``[axis, position × axis]`` with numpy's cross product, not
through mixers.geometry). Motor n is the thruster on channel n. Mapping (the document's): forward ↔ X,
lateral ↔ Y, throttle ↔ −Z (ArduSub's throttle is up, FRD z is down), roll/pitch/yaw ↔ K/M/N. Every sign must
match, a zero factor must be a zero entry, and within a factor column the nonzero entries must have the table's
relative magnitudes (all 1 in these two frames).
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "ardusub-frames.md"
VEHICLES = ROOT / "auv" / "config" / "vehicles"

FACTORS = ("roll", "pitch", "yaw", "throttle", "forward", "lateral")
#: factor → (row of [X, Y, Z, K, M, N], sign that maps the factor's direction onto the row's)
ROW_OF = {"forward": (0, 1.0), "lateral": (1, 1.0), "throttle": (2, -1.0), "roll": (3, 1.0), "pitch": (4, 1.0),
          "yaw": (5, 1.0)}
FRAMES = {"bluerov2": "VECTORED", "bluerov2-heavy": "VECTORED_6DOF"}


def _number(cell: str) -> float:
    return float(cell.strip().replace("−", "-").replace("+", ""))


def factor_table() -> dict[str, dict[int, dict[str, float]]]:
    """``{frame: {motor: {factor: value}}}`` from the table of docs/ardusub-frames.md."""
    out: dict[str, dict[int, dict[str, float]]] = {}
    header = "| frame | motor | " + " | ".join(FACTORS) + " |"
    text = DOC.read_text(encoding="utf-8")
    assert header in text, f"{DOC}: the factor table's header changed (expected {header!r})"
    for line in text[text.index(header):].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        frame, motor, values = cells[0], int(cells[1]), cells[2:]
        assert re.fullmatch(r"[A-Z0-9_]+", frame) and len(values) == len(FACTORS), line
        out.setdefault(frame, {})[motor] = {f: _number(v) for f, v in zip(FACTORS, values)}
    return out


def wrench_columns(path: Path) -> dict[int, np.ndarray]:
    """``{channel: [axis, position × axis]}`` of a vehicle file, computed from its TOML."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    cols = {}
    for t in data["thrusters"]:
        a = np.asarray(t["axis"], float)
        a = a / np.linalg.norm(a)
        cols[t["channel"]] = np.concatenate([a, np.cross(np.asarray(t["position_m"], float), a)])
    return cols


def mismatches(table: dict[int, dict[str, float]], cols: dict[int, np.ndarray]) -> list[str]:
    """What differs between a frame's factor table and a vehicle's wrench columns (empty: they agree)."""
    bad = []
    if sorted(cols) != sorted(table):
        return [f"channels {sorted(cols)} are not the motors {sorted(table)}"]
    for factor, (row, sign) in ROW_OF.items():
        f = np.array([table[m][factor] for m in sorted(table)])
        e = sign * np.array([cols[m][row] for m in sorted(table)])
        scale = float(np.abs(e).max())
        if not f.any():
            if scale > 1e-12:
                bad.append(f"{factor}: the table has no {factor} factor, the vehicle makes {e}")
            continue
        # zero where the table is zero, and the table's signs and relative magnitudes elsewhere
        want = f / np.abs(f).max()
        got = e / scale if scale > 0 else e
        if not np.allclose(got, want, rtol=0, atol=1e-9):
            bad.append(f"{factor}: normalised effectiveness {np.round(got, 6)} vs factors {want}")
    return bad


def test_the_document_holds_both_frames():
    t = factor_table()
    assert sorted(t["VECTORED"]) == list(range(1, 7))
    assert sorted(t["VECTORED_6DOF"]) == list(range(1, 9))
    # Facts the vehicle files lean on: VECTORED has no pitch factor at all; VECTORED_6DOF has one per vertical.
    assert not any(m["pitch"] for m in t["VECTORED"].values())
    assert [m for m, v in t["VECTORED_6DOF"].items() if v["pitch"]] == [5, 6, 7, 8]


@pytest.mark.parametrize("vehicle", sorted(FRAMES))
def test_vehicle_effectiveness_has_the_factor_tables_signs_and_magnitudes(vehicle):
    table = factor_table()[FRAMES[vehicle]]
    assert mismatches(table, wrench_columns(VEHICLES / f"{vehicle}.toml")) == []


def test_the_check_catches_a_wrong_layout(tmp_path):
    """Two motors swapped on their channels, or one axis reversed, must be reported (the check can fail)."""
    table = factor_table()["VECTORED_6DOF"]
    cols = wrench_columns(VEHICLES / "bluerov2-heavy.toml")
    swapped = dict(cols)
    swapped[5], swapped[6] = cols[6], cols[5]
    assert any(m.startswith("roll") for m in mismatches(table, swapped))
    reversed_ = dict(cols)
    reversed_[1] = -cols[1]
    assert {m.split(":")[0] for m in mismatches(table, reversed_)} == {"yaw", "forward", "lateral"}
    # the VECTORED frame's table against the Heavy's eight thrusters: wrong motor count
    assert mismatches(factor_table()["VECTORED"], cols)


def test_the_vectored_frame_declares_its_missing_pitch_passive():
    from auv.config import load_vehicle

    v2 = load_vehicle("bluerov2")
    heavy = load_vehicle("bluerov2-heavy")
    assert v2.passive_dofs == ("pitch",) and heavy.passive_dofs == ()
    # the restoring moment the passive pitch relies on: centre of buoyancy above the centre of gravity
    assert v2.cob_m[2] < 0.0 and v2.buoyancy_N > 0.0
    # ArduSub's motor n is on channel n and ESC n − 1, in file order
    for veh in (v2, heavy):
        assert [t.channel for t in veh.thrusters] == list(range(1, len(veh.thrusters) + 1))
        assert [t.esc_index for t in veh.thrusters] == list(range(len(veh.thrusters)))


def test_the_repository_does_not_read_the_shared_notes():
    """The frame facts are copied into docs/: nothing under the package or tests directories reads ../shared."""
    offenders = [p for d in ("auv", "autopilot", "hil_plant", "mixers", "tools", "tests")
                 for p in (ROOT / d).rglob("*.py") if "../shared" in p.read_text(encoding="utf-8")
                 and p.name != Path(__file__).name]
    assert offenders == []
