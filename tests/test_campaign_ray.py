"""A campaign on Ray (the ``cluster`` extra): the same rows as serially, on one local Ray session for the module
(2 CPUs, loopback only, no dashboard), which the campaign uses as it is and leaves running; the test shuts it
down."""
import pytest

ray = pytest.importorskip("ray")

from autopilot.campaign.run import run_campaign  # noqa: E402
from autopilot.campaign.spec import parse_spec  # noqa: E402


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def test_ray_gives_the_serial_rows(ray_session, tmp_path):
    spec = parse_spec({
        "campaign": {"name": "r", "scenario": "bluerov-helix", "duration_s": 1.0, "controllers": ["mlnn", "pid"],
                     "mode": "montecarlo", "cases": 2, "seed": 8},
        "axes": {"mass": {"range": [0.7, 1.3]}, "noise": {"range": [0.5, 2.0]}, "seed": {"range": [0, 100]}},
    }, "r.toml")
    on_ray = run_campaign(spec, tmp_path, ray="local", report=False)
    assert ray.is_initialized()  # a session the campaign did not start is not its to stop
    serial = run_campaign(spec, workers=1)
    assert (on_ray.ran, serial.ran) == (4, 4)
    assert [r["key"] for r in on_ray.rows] == [c.key for c in spec.cases()]
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in on_ray.rows] == \
        [{k: v for k, v in r.items() if k != "wall_s"} for r in serial.rows]
    again = run_campaign(spec, tmp_path, ray="local", report=False)  # resumes on Ray too
    assert (again.ran, again.resumed) == (0, 4)
