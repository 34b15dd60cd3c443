"""--params FILE: MAVProxy's and QGroundControl's formats; all or nothing; saved files MAVProxy's parser reads."""
from __future__ import annotations

import pytest
from pymavlink import mavparm

from auv.config import load_scenario, load_vehicle
from autopilot.params.files import ParamFileError, load_into, parse, save
from autopilot.params.store import SetContext, store_for
from autopilot.pipeline import ControlPipeline
from autopilot.safety.config import SafetyConfig

CTX = SetContext(engaged=False)


def _store():
    sc = load_scenario("paper-helix")
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", 1 / sc.rate_hz, actuators="thrusters")
    return store_for(pipe, SafetyConfig())


def test_round_trip_and_mavproxy_reads_what_we_save(tmp_path):
    a = _store()
    for name, v in (("NNB_LAM1", 40.5), ("NN1_LEAK", 1.234e-4), ("FS_BATT_V", 0.0), ("FS_LEAK", 0.0)):
        assert a.set(name, v, CTX).accepted
    f = tmp_path / "run.parm"
    save(a, f, header="autopilot parameters\npaper-helix")
    b = _store()
    load_into(b, f, CTX)
    assert b.values == a.values  # exact: repr round-trips every double
    d = mavparm.MAVParmDict()
    d.load(str(f))  # MAVProxy's own parser (pymavlink.mavparm), what `param load` uses
    assert set(d) == set(a.values) and all(d[k] == pytest.approx(v, rel=1e-15) for k, v in a.values.items())


def test_qgroundcontrol_format_skips_other_components(tmp_path):
    f = tmp_path / "qgc.params"
    f.write_text("# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n"
                 "1\t1\tPSC_POSXY_P\t1.000000000000000000\t9\n"
                 "1\t191\tNNB_LAM1\t36.000000000000000000\t9\n"
                 "1\t191\tFS_TRK_ERR\t3.000000000000000000\t9\n")
    st = _store()
    pf = load_into(st, f, CTX, component_id=191)
    assert pf.fmt == "qgc" and pf.skipped_other_component == 1
    assert (st.get("NNB_LAM1"), st.get("FS_TRK_ERR")) == (36.0, 3.0)


def test_a_bad_file_names_every_bad_line_and_applies_nothing(tmp_path):
    f = tmp_path / "bad.parm"
    f.write_text("# tuned on the bench\nNNB_LAM1 40   # fine\nNNB_LAMBDA1 40\nFS_TRK_ERR 900\n"
                 "CTL_RATE_HZ 50\nNN1_GAM_W fast\n")
    st = _store()
    before = dict(st.values)
    with pytest.raises(ParamFileError) as e:
        load_into(st, f, CTX)
    errs = e.value.errors
    assert len(errs) == 1 and f"{f}:6: NN1_GAM_W" in errs[0] and "not a number" in errs[0]  # syntax first
    f.write_text("NNB_LAM1 40\nNNB_LAMBDA1 40\nNNB_LAM1 41\n")
    with pytest.raises(ParamFileError) as e:
        load_into(st, f, CTX)
    errs = e.value.errors
    assert f"{f}:2: NNB_LAMBDA1: unknown parameter; did you mean NNB_LAM1?" in errs
    assert any(f"{f}:3: NNB_LAM1: set twice (first on line 1)" in x for x in errs)
    f.write_text("NNB_LAM1 40\nFS_TRK_ERR 900\nCTL_RATE_HZ 50\n")
    with pytest.raises(ParamFileError) as e:
        load_into(st, f, CTX)
    errs = e.value.errors
    assert len(errs) == 2
    assert errs[0].startswith(f"{f}:2: FS_TRK_ERR: 900 outside") and "use a value in 0.1 … 100" in errs[0]
    assert errs[1].startswith(f"{f}:3: CTL_RATE_HZ: ") and "remove the line" in errs[1]
    assert st.values == before and st.pending == []  # line 1 was good, and is not applied either


def test_mixed_formats_refused(tmp_path):
    f = tmp_path / "mixed.parm"
    f.write_text("NNB_LAM1 40\n1\t191\tNNB_LAM2\t3000\t9\n")
    with pytest.raises(ParamFileError, match=":2: a qgc line in a mavproxy file"):
        parse(f)
