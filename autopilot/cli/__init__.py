"""``autopilot``: command-line entry (subcommands ``run``, ``demo``, ``check``, ``replay`` and ``campaign``).

Every ``run`` and ``demo`` writes a run directory (tlog, per-cycle log, configuration;
layout in :mod:`autopilot.logs`) that ``replay`` re-runs bit for bit.

Examples
--------
    autopilot demo                                   # paper-helix through the thrusters, lockstep, 120 s
    autopilot demo --duration 20 --json
    autopilot demo --realtime --duration 10 --controller pid
    autopilot demo --output can --duration 20 --json      # thrusters over DroneCAN (loopback hub), sensors MAVLink
    autopilot run --connect udpin:127.0.0.1:14550 --scenario paper-helix --controller mlnn
    autopilot run --connect udpin:127.0.0.1:14550 --lockstep --duration 30 --log-dir runs/hil
    autopilot check --connect udpin:0.0.0.0:14550 --output ardusub-lua     # preflight (docs/first-dive.md)
    autopilot run --connect udpin:0.0.0.0:14550 --output ardusub-lua --thrust-scale 0.3 --dry-run
    autopilot demo --scenario bluerov-helix --mission docs/missions/bluerov-box.waypoints --duration 200
    autopilot run --connect udpin:127.0.0.1:14550 --gcs udpin:127.0.0.1:14560   # a ground station's own endpoint
    autopilot replay runs/<run directory> --json     # same commands, bit for bit? (autopilot.replay.run)
    autopilot replay someone-elses.tlog              # open loop on a foreign log: what would it command?
    autopilot campaign docs/campaigns/bluerov-grid-small.toml --dry-run   # a campaign's cases (docs/campaigns.md)
    autopilot campaign docs/campaigns/bluerov-montecarlo.toml --out runs/mc   # re-run: only the missing cases
    autopilot tune --vehicle bluerov --budget 4 --cases 2 --duration 20   # gains for a vehicle (docs/tuning.md)

Exit status: 0 done, 1 the run diverged (replay: the outputs differ; demo: also
when the plant's state diverged), 2 bad arguments/configuration, 3 the link or the
plant failed, 4 the run left the path: run and demo, its position error over the
last half (demo: the true one; run: the autopilot's ‖e1‖) above max(1 m, 10 × the
law's designed floor M ρ1/λ1; a --dry-run is not judged). The end-of-run table
says why ("LEFT THE PATH: …").
"""
from __future__ import annotations

import sys

from auv.config.validate import ConfigError
from autopilot.cli.common import set_rt_priority, stderr
from autopilot.cli.parser import check_args, parser

__all__ = ["main", "parser", "set_rt_priority"]


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.command == "replay":  # its own options (autopilot.replay.run)
        from autopilot.replay.run import main as replay_main
        try:
            return replay_main(args)
        except ConfigError as exc:
            stderr(f"error: {exc}")
            return 2
    if args.command == "campaign":  # its own options and exit status (autopilot.campaign.cli)
        from autopilot.campaign.cli import main as campaign_main
        return campaign_main(args)
    if args.command == "tune":  # its own options and exit status (autopilot.cli.tune)
        from autopilot.cli.tune import main as tune_main
        return tune_main(args)
    check_args(ap, args)
    if args.rt_priority is not None:
        set_rt_priority(args.rt_priority)
    try:
        if args.command == "check":
            from autopilot.preflight.check import main as check_main
            return check_main(args, stderr)
        if args.command == "demo":
            from autopilot.cli.demo import demo_main
            return demo_main(ap, args)
        from autopilot.cli.run import run_main
        return run_main(ap, args)
    except ConfigError as exc:
        stderr(f"error: {exc}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
