"""``autopilot demo``: the HIL plant as a child process and the autopilot against it over loopback."""
from __future__ import annotations

import json
from pathlib import Path

from autopilot.cli.common import Progress, exit_status, install_signals, stderr


def demo_main(ap, args) -> int:
    from autopilot.sim.demo import Demo, DemoError, DemoOptions
    from autopilot.io.mavlink_link import LinkError
    from autopilot.report import format_table

    opts = DemoOptions(scenario=args.scenario, controller=args.controller, vehicle=args.vehicle,
                       duration_s=args.duration or 120.0, realtime=args.realtime, rate_hz=args.rate,
                       run_dir=args.run_dir, output=args.output, can=args.can,
                       delay_compensation_s=getattr(args, "delay_compensation", "scenario"),
                       gain_schedule=args.gain_schedule, log_rate=args.log_rate,
                       mission=args.mission, home=args.home, engine=args.engine)
    prog = Progress(f"{Path(args.scenario).stem}/{args.controller}", True)
    demo = Demo(opts, console=stderr, progress=prog)
    install_signals(demo.request_stop)
    try:
        s = demo.run()
    except (DemoError, LinkError, OSError) as exc:
        prog.done()
        stderr(f"error: {exc}")
        return 3
    prog.done()
    if args.json:
        print(json.dumps(s))
    else:
        print(format_table(s))
    return exit_status(s, said=not args.json)
