"""``autopilot tune --controller pid`` (autopilot/tune/pid_gains.py): the PID baseline searched as the NN laws are.

* the rule: the four searched gains give PIDConfig's own nine defaults (the class, not the tune, is the oracle);
* the gate: the rate loop with one period of delay and no lag is ``z² − z + g``, whose roots reach the unit
  circle at ``g = kp_rate dt = 1`` (closed form), so at a margin of 2 a kp_rate of 50 /s at 100 Hz is the edge;
* the search with a stand-in campaign: the rule first, never worse, nothing beyond the gate flown;
* a real (small) tune writes a ``[controller.pid]`` table that ``autopilot campaign`` flies to the same rows.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import tomllib

import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.core.pid import PIDConfig
from autopilot.tune.context import loop_context
from autopilot.tune.pid_gains import PID_PARAMS, PidGains, pid_gate, pid_gains_of_config, pid_search_box

RULE_FIELDS = ("kp_pos", "kd_pos", "ki_pos", "kp_depth", "kv_depth", "ki_depth", "kp_att", "kp_rate", "ki_rate")


def test_the_rule_from_four_gains_is_the_configs_defaults():
    cfg = PIDConfig()
    got = pid_gains_of_config(cfg).config_values()
    assert got == {f: getattr(cfg, f) for f in RULE_FIELDS}
    assert PidGains(0.5, 2.0, 5.0, 30.0).config_values()["ki_rate"] == 225.0  # 30² / 4


@pytest.fixture(scope="module")
def one_period_no_lag():
    """A context whose rate loop is ``z² − z + g``: no thruster lag, one period of delay the predictor misses."""
    ctx = loop_context(load_scenario("paper-helix"), load_vehicle("paper"), "mlnn", actuators="ideal")
    timing = dataclasses.replace(ctx.timing, delay_s=ctx.dt, predictor_s=0.0, lag_s=0.0)
    return dataclasses.replace(ctx, timing=timing, spread_s=0.0)


def test_the_gate_is_the_closed_form_edge(one_period_no_lag):
    ctx = one_period_no_lag
    assert ctx.dt == pytest.approx(0.01)
    edge = 1.0 / (2.0 * ctx.dt)  # g* = 1, margin 2
    base = PidGains(0.25, 1.25, 5.0, 20.0)
    assert pid_gate(ctx, base.replace(kp_rate=0.99 * edge)).ok
    bad = pid_gate(ctx, base.replace(kp_rate=1.01 * edge))
    assert not bad.ok and "kp_rate below 50" in bad.reason
    box = pid_search_box(ctx, base, 4.0)
    assert box["kp_rate"][1] == pytest.approx(edge, rel=1e-6)  # 4 × 20 = 80 cut at the edge
    assert box["kp_pos"] == pytest.approx((0.0625, 1.0))


class FakeCampaign:
    """Rows as a campaign gives them: the error is least near kd_pos 2, kp_rate 30; kp_pos above 0.6 "diverges"."""

    def __init__(self):
        self.calls = []

    def __call__(self, g, number):
        self.calls.append((number, g))
        err = 0.05 + 0.02 * abs(math.log(g.kd_pos / 2.0)) + 0.01 * abs(math.log(g.kp_rate / 30.0))
        div = g.kp_pos > 0.6
        return [{"key": f"{number}-{i}", "diverged": div and i == 0, "diverged_at_s": 1.0 if div and i == 0 else None,
                 "max_pos_err_last_half_m": None if div and i == 0 else err * (1 + 0.1 * i),
                 "saturated_fraction": 0.0, "energy_Ns": 10.0, "duration_s": 10.0} for i in range(2)]


def test_search_starts_from_the_rule_and_never_flies_beyond_the_gate(one_period_no_lag):
    pytest.importorskip("optuna")
    from autopilot.tune.search import search

    ctx = one_period_no_lag
    start = pid_gains_of_config(PIDConfig())
    ev = FakeCampaign()
    res = search(ev, ctx, start, budget=12, seed=1, gate=lambda g: pid_gate(ctx, g),
                 bounds=pid_search_box(ctx, start, 4.0))
    assert ev.calls[0] == (0, start) and res.evaluated == 12 == len(ev.calls)
    assert res.best is not None and res.best.value <= res.start.value
    assert all(g.kp_rate * ctx.dt * 2.0 < 1.0 for _, g in ev.calls)  # the closed form's edge, never crossed
    assert all(t.state != "rejected" or t.gains.kp_pos > 0.6 for t in res.trials)
    assert set(res.box) == set(PID_PARAMS)


def test_a_small_pid_tune_writes_gains_the_campaign_flies_the_same(tmp_path):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    r = subprocess.run([sys.executable, "-m", "autopilot", "tune", "--vehicle", "bluerov", "--controller", "pid",
                        "--budget", "3", "--cases", "2", "--duration", "8", "--workers", "1", "--seed", "2",
                        "--out", str(out), "--json", "--quiet"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["controller"] == "pid" and summary["gains_searched"] == list(PID_PARAMS)
    assert {k: summary["start"][k] for k in PID_PARAMS} == pid_gains_of_config(PIDConfig()).as_dict()
    best = summary["best"]
    table = tomllib.loads((out / "gains.toml").read_text())["controller"]["pid"]
    assert {k: table[k] for k in PID_PARAMS} == {k: best[k] for k in PID_PARAMS}
    assert table == PidGains(**{k: best[k] for k in PID_PARAMS}).config_values()
    header = (out / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[2:6] == list(PID_PARAMS)
    # the campaign the best was judged on, flown again by `autopilot campaign`: the same errors
    c = subprocess.run([sys.executable, "-m", "autopilot", "campaign", str(out / "campaign.toml"), "--out",
                        str(tmp_path / "again"), "--workers", "1", "--json"], capture_output=True, text=True,
                       timeout=600)
    assert c.returncode == 0, c.stderr
    again = [json.loads(line) for line in (tmp_path / "again" / "results.jsonl").read_text().splitlines()]
    flown = {row["key"]: row for row in map(json.loads, (out / "cases" / "results.jsonl").read_text().splitlines())}
    assert len(again) == 2
    for row in again:  # the same configuration (gains included) hashes to a case the tune flew, with the same error
        assert row["overrides"] == {"pid": table}
        assert row["max_pos_err_last_half_m"] == flown[row["key"]]["max_pos_err_last_half_m"]
