"""``autopilot tune`` end to end (autopilot/cli/tune.py): real campaigns of short cases (2 cases × 2 s, a budget of
3), the files it writes, the result never worse than its start on its own campaign (recomputed from the results
the campaign wrote to disk), inside the stability margin, the same seed giving the same gains, and bad input.

Called through ``main`` with a namespace parsed by a parser of our own with ``add_arguments`` (the lead registers
the subcommand); one worker (the cases in this process: no process start-up per campaign).
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import tomllib
from pathlib import Path

import pytest

from autopilot.cli.tune import add_arguments, main
from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.core.stability import analyse

QUICK = ["--vehicle", "bluerov", "--budget", "3", "--cases", "2", "--duration", "2", "--workers", "1", "--quiet"]


def _parse(argv):
    p = argparse.ArgumentParser(prog="autopilot tune")
    add_arguments(p)
    return p.parse_args(argv)


def _rows_on_disk(out: Path) -> dict[str, dict]:
    rows = {}
    for line in (out / "cases" / "results.jsonl").read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            rows[r["key"]] = r
    return rows


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    pytest.importorskip("optuna")
    out = tmp_path_factory.mktemp("tune") / "bluerov"
    args = _parse(QUICK + ["--out", str(out), "--seed", "2"])
    assert main(args) == 0
    return out


def test_files_and_the_gains_section(tuned):
    out = tuned
    for name in ("gains.toml", "trials.csv", "tune.json", "campaign.toml", "report.md", "report.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "tune.json").read_text())
    gains = tomllib.loads((out / "gains.toml").read_text())["controller"]["all"]
    best = summary["best"]
    assert gains["lambda1"] == best["lambda1"] and gains["lambda2"] == best["lambda2"]
    assert gains["lambda3"] == best["lambda3"] and gains["rho"] == [best["rho1"], 0.0, 0.0]
    with open(out / "trials.csv") as f:
        trials = list(csv.DictReader(f))
    assert len(trials) == len(summary["trials"])
    assert trials[0]["state"] in ("complete", "rejected") and int(trials[0]["number"]) == 0
    assert sum(1 for t in trials if t["state"] != "pruned") == 3  # the budget: campaigns flown
    # the start is the first design, flown first
    assert {k: summary["start"][k] for k in ("lambda1", "lambda2", "lambda3", "rho1")} == summary["design"]["gains"]


def test_never_worse_than_the_start_on_its_own_campaign(tuned):
    # Recomputed from what the campaign wrote to disk (results.jsonl), matched to each candidate by the keys of its
    # campaign's cases: the best's cost is at most the start's.
    from autopilot.campaign.spec import load_spec
    from autopilot.tune.cost import CostWeights, robust_cost
    from autopilot.tune.gains import Gains

    out = tuned
    summary = json.loads((out / "tune.json").read_text())
    disk = _rows_on_disk(out)
    spec = load_spec(out / "campaign.toml")  # the best's campaign; the start's is the same cases, other gains
    cap = 6 * 51.4  # bluerov: six T200s at 51.4 N forward

    def cost_of(rec):
        g = Gains(lambda1=rec["lambda1"], lambda2=rec["lambda2"], lambda3=rec["lambda3"], rho1=rec["rho1"])
        keys = [c.key for c in spec.with_overrides(g.overrides()).cases()]
        assert all(k in disk for k in keys)
        return robust_cost([disk[k] for k in keys], CostWeights(**summary["weights"]), cap).value

    best, start = cost_of(summary["best"]), cost_of(summary["start"])
    assert best == pytest.approx(summary["best"]["cost_m"], rel=1e-12)
    assert best <= start
    # and the best's own campaign is the one campaign.toml describes (its cases are the best's rows)
    assert {c.key for c in spec.cases()} <= set(disk)


def test_result_inside_the_stability_margin(tuned):
    from auv.config import load_scenario, load_vehicle
    from autopilot.tune.context import loop_context
    from autopilot.tune.gains import Gains

    summary = json.loads((tuned / "tune.json").read_text())
    b = summary["best"]
    ctx = loop_context(load_scenario("bluerov-helix"), load_vehicle("bluerov"))
    g = Gains(lambda1=b["lambda1"], lambda2=b["lambda2"], lambda3=b["lambda3"], rho1=b["rho1"])
    for r in analyse(ctx.loop_gains(g), ctx.timing, ctx.filter, ctx.command_filter):
        assert r.radius < 1.0 and r.gain_margin >= MIN_GAIN_MARGIN, r


def test_same_seed_same_result(tuned, tmp_path):
    # A fresh output directory (nothing read back): the same options and seed fly the same candidates.
    out2 = tmp_path / "again"
    assert main(_parse(QUICK + ["--out", str(out2), "--seed", "2"])) == 0
    a = json.loads((tuned / "tune.json").read_text())
    b = json.loads((out2 / "tune.json").read_text())
    strip = lambda ts: [{k: v for k, v in t.items() if k != "wall_s"} for t in ts]  # noqa: E731
    assert strip(a["trials"]) == strip(b["trials"])
    assert (tuned / "gains.toml").read_text().split("[controller.all]")[1] == \
        (out2 / "gains.toml").read_text().split("[controller.all]")[1]


def test_json_output(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "j"
    argv = ["--vehicle", "bluerov", "--budget", "1", "--cases", "1", "--duration", "1", "--workers", "1", "--quiet",
            "--no-baseline", "--json", "--out", str(out)]
    assert main(_parse(argv)) == 0
    text = capsys.readouterr().out
    obj = json.loads(text)  # one JSON object, nothing else on stdout
    assert obj["best"]["number"] == 0 and obj["baseline"] is None and obj["counts"]["complete"] == 1


@pytest.mark.parametrize("argv,needle", [
    (["--vehicle", "no/such/vehicle.toml"], "no/such/vehicle.toml"),
    (["--vehicle", "bluerov", "--budget", "0"], "--budget"),
    (["--vehicle", "bluerov", "--duration", "0"], "--duration"),
    (["--vehicle", "bluerov", "--start", "no-such-gains.toml"], "no-such-gains.toml"),
    (["--vehicle", "bluerov", "--scenario", "no-such-scenario"], "no-such-scenario"),
])
def test_bad_input_exits_2_naming_it(argv, needle, tmp_path, capsys):
    pytest.importorskip("optuna")
    assert main(_parse(argv + ["--out", str(tmp_path / "x"), "--quiet"])) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert not (tmp_path / "x").exists()  # nothing flown or written


def test_a_start_file_without_gains_exits_2(tmp_path, capsys):
    pytest.importorskip("optuna")
    f = tmp_path / "g.toml"
    f.write_text("[controller.mlnn]\nlambda1 = 3.0\n")
    assert main(_parse(["--vehicle", "bluerov", "--start", str(f), "--quiet"])) == 2
    assert "[controller.all]" in capsys.readouterr().err


def test_without_optuna_a_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna now raises ImportError
    assert main(_parse(["--vehicle", "bluerov", "--out", str(tmp_path / "x")])) == 2
    err = capsys.readouterr().err
    assert "optuna" in err and "pip install -e '.[tune]'" in err
    assert not (tmp_path / "x").exists()


def test_delay_off_the_control_periods_exits_2(tmp_path, capsys):
    pytest.importorskip("optuna")
    assert main(_parse(["--vehicle", "bluerov", "--delay", "0.015", "--quiet", "--out", str(tmp_path / "x")])) == 2
    err = capsys.readouterr().err
    assert "--delay 0.015" in err and "whole control periods" in err


def test_a_campaign_spec_gives_the_axes_and_the_scenario(tmp_path):
    # docs/campaigns/bluerov-grid-small.toml: its axes (plant mass, a dead heave thruster) drawn as a Monte-Carlo of
    # the tune's cases, its scenario (no --scenario), the tune's controller, duration and seed.
    pytest.importorskip("optuna")
    spec = Path(__file__).resolve().parents[1] / "docs" / "campaigns" / "bluerov-grid-small.toml"
    out = tmp_path / "c"
    argv = ["--vehicle", "bluerov", "--campaign", str(spec), "--budget", "1", "--cases", "2", "--duration", "1",
            "--workers", "1", "--quiet", "--no-baseline", "--out", str(out)]
    assert main(_parse(argv)) == 0
    written = tomllib.loads((out / "campaign.toml").read_text())
    assert set(written["axes"]) == {"mass", "thruster", "thruster_gain"}
    c = written["campaign"]
    assert (c["scenario"], c["controllers"], c["cases"], c["duration_s"], c["mode"]) == \
        ("bluerov-helix", ["mlnn"], 2, 1.0, "montecarlo")
