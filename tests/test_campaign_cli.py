"""``autopilot campaign`` as a command: --dry-run, --json, --only (the reproducing command gives the campaign's
row), a bad spec (exit 2 naming the file and the field), --help with an example spec."""
import json
import os
import subprocess
import sys
from pathlib import Path

from autopilot.campaign.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

SPEC = """
[campaign]
name = "cli"
scenario = "bluerov-helix"
duration_s = 1.0
controllers = ["mlnn", "pid"]
mode = "grid"
[axes.mass]
values = [0.8, 1.2]
"""


def autopilot(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "autopilot", "campaign", *map(str, args)], env=ENV, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_dry_run_lists_the_cases_and_runs_nothing(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SPEC)
    r = autopilot(f, "--dry-run", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("campaign cli: 4 cases (grid, 2 controllers; 1 s each)")
    keys = [c.key for c in load_spec(f).cases()]  # the same keys in another process
    assert [line.split()[1] for line in lines[1:]] == keys
    j = autopilot(f, "--dry-run", "--json")
    doc = json.loads(j.stdout)
    assert doc["count"] == 4 and [c["key"] for c in doc["cases"]] == keys
    assert not (tmp_path / "out").exists()


def test_a_run_its_json_and_the_command_that_reproduces_a_case(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SPEC)
    out = tmp_path / "out"
    r = autopilot(f, "--out", out, "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # one JSON object
    assert (doc["cases"], doc["ran"], doc["resumed"], doc["out_dir"]) == (4, 4, 0, str(out))
    assert set(doc["summary"]["controllers"]) == {"mlnn", "pid"} and "4/4" in r.stderr  # progress on stderr
    report = json.loads((out / "report.json").read_text())
    rows = {json.loads(line)["key"]: json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()}
    case = report["cases"][3]
    argv = case["command"].split()
    assert argv[:3] == ["autopilot", "campaign", str(f)] and argv[3:5] == ["--only", case["key"]]
    again = autopilot(*argv[2:], "--json")
    assert again.returncode == 0, again.stderr
    row = json.loads(again.stdout)
    drop = ("wall_s",)
    assert {k: v for k, v in row.items() if k not in drop} == {k: v for k, v in rows[case["key"]].items()
                                                                 if k not in drop}
    assert Path(argv[-1]).joinpath("results.jsonl").is_file()
    text = autopilot(f, "--only", case["key"][:6], "--out", tmp_path / "o2")  # a prefix, the row as text
    assert text.returncode == 0 and "key" in text.stdout and case["key"] in text.stdout


def test_a_bad_spec_exits_2_naming_the_file_and_the_field(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(SPEC.replace("values = [0.8, 1.2]", "values = [0.8, 12.0]"))
    r = autopilot(f)
    assert r.returncode == 2 and f"{f}: axes.mass.values[1]: 12.0 out of range" in r.stderr, r.stderr
    assert r.stdout == ""
    f.write_text(SPEC)
    r = autopilot(f, "--only", "ffffffffffff", "--out", tmp_path / "o")
    assert r.returncode == 2 and "--only ffffffffffff: no case has this key" in r.stderr


def test_help_shows_an_example_spec():
    r = autopilot("--help")
    assert r.returncode == 0
    assert "[campaign]" in r.stdout and "[axes.mass]" in r.stdout and "--ray" in r.stdout and "Exit status" in r.stdout
