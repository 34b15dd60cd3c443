"""Run logs: every run of ``autopilot run`` and ``autopilot demo`` writes a run directory that replay re-runs.

Run directory (default ``runs/<UTC timestamp>-<scenario>-<controller>[-run]/``)::

    config.json     the effective configuration: every command-line option, the runner settings, the
                    pipeline arguments, the output route, initial thrust, seeds, software versions, and
                    ``recording`` (tlog epoch offset, file names); written first, atomically
    scenario.toml   copies of the scenario and vehicle files as used (replay loads these, so it does
    vehicle.toml    not depend on the built-in files staying the same)
    mavlink.tlog    every MAVLink message in and out (:mod:`autopilot.logs.tlog`: 8-byte big-endian µs
                    timestamp + raw packet; pymavlink's ``mavlogdump.py`` and ``mavlink_connection`` read it);
                    in a long run the newest records, the older ones in ``mavlink.000001.tlog.xz`` …
    mavlink.tlog.xz a finished long run's whole tlog, xz-compressed (replaces the above; ``xz -dk
                    mavlink.tlog.xz`` gives the plain tlog for pymavlink, MAVProxy, QGroundControl)
    cycles.npy      the per-cycle controller log while the run goes (append-only journal of the logged
    cycle_times.npy rows; every cycle's times), older parts in ``cycles.000001.npy.xz`` …
    autopilot.npz   the per-cycle controller log of a finished run (:mod:`autopilot.logs.cycle_log`,
                    schema ``autopilot_cycles`` version 1); replaces the journals
    can.blf         CAN frames in and out, when CAN is used (:mod:`autopilot.logs.can_log`)
    summary.json    the run's summary; written last, so its absence means the autopilot did not end
                    normally (killed, crashed)
    truth.npz       demo only: the HIL plant's ground truth (:mod:`hil_plant.truth_log`; while it runs,
                    ``truth_rows.npy`` and ``truth_frames.npy``)
    plant.log       demo only: the plant's stderr

Durability: the tlog, the journal and the CAN log are flushed at least once per
second of wall time and every 100 cycles (:class:`~autopilot.logs.recorder.RunRecorder`),
each with whole-record writes; JSON files are replaced atomically. A kill loses at
most the last second, and what is left opens with :func:`~autopilot.logs.run_dir.open_run_dir`,
:func:`~autopilot.logs.cycle_log.load_cycles` and :func:`~autopilot.logs.tlog.read_tlog`
(which drop a cut last record), and ``autopilot replay`` replays it as far as it goes.

Long runs: constant memory and a small directory (:class:`~autopilot.logs.recorder.RunRecorder`).
The cycle log keeps a row for every cycle of the first 20 s and then 2 a second
(``--log-rate full`` or ``--log-rate HZ`` for more; :class:`~autopilot.logs.cycle_log.LogRate`),
and every cycle's times; the tlog keeps every message, so ``autopilot replay`` re-runs the loop
on every input and compares every command and every logged row bit for bit, and with ``--out``
writes every row. In memory: the newest 4096 rows (:class:`~autopilot.logs.cycle_log.CycleLog`),
the run's tracking figures as running statistics (:mod:`~autopilot.logs.cycle_stats`), the first
and newest announcements (:mod:`~autopilot.logs.events`). Each stream is sealed into segments
(2 MiB of tlog, 256 KiB of journal), compressed with xz by a background thread's child process
(:mod:`~autopilot.logs.segments`); a run shorter than one tlog segment (about a minute at 100 Hz)
keeps its plain ``mavlink.tlog``. Measured (``tools/bench_long_run.py --realtime --duration 1200``,
bluerov-helix at 100 Hz, against the HIL plant): the autopilot's resident memory 127.20 MiB after the
first minute and 127.21 MiB at the end of 20 minutes (0.03 MiB/h), the plant's flat at 64.02 MiB;
the run directory 19.2 MB (0.96 MB a minute; 0.93 MB a minute while running), of which the tlog
0.74 MB a minute. Before: 135 → 249 MB, 67 → 104 MB and 7.2 MB a minute.

Modules: :mod:`~autopilot.logs.tlog` (tlog framing, writer, robust reader),
:mod:`~autopilot.logs.cycle_log` (schema, in-memory log, journal, reader, log rate),
:mod:`~autopilot.logs.cycle_stats` (running tracking figures), :mod:`~autopilot.logs.segments`
(sealed, compressed segments), :mod:`~autopilot.logs.events` (the bounded announcements),
:mod:`~autopilot.logs.recorder` (stamping clock, recording link, the run directory's writer),
:mod:`~autopilot.logs.run_dir` (where runs go, ``autopilot run``'s configuration, reading a run directory),
:mod:`~autopilot.logs.can_log` (the CAN log hook), :mod:`~autopilot.logs.audit` (what a foreign log offers).
Replay itself is :mod:`autopilot.replay.run` with :mod:`autopilot.replay.link`.
"""
