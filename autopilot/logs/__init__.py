"""Run logs: every run of ``autopilot run`` and ``autopilot demo`` writes a run directory that replay re-runs.

Run directory (default ``runs/<UTC timestamp>-<scenario>-<controller>[-run]/``)::

    config.json     the effective configuration: every command-line option, the runner settings, the
                    pipeline arguments, the output route, initial thrust, seeds, software versions, and
                    ``recording`` (tlog epoch offset, file names); written first, atomically
    scenario.toml   copies of the scenario and vehicle files as used (replay loads these, so it does
    vehicle.toml    not depend on the built-in files staying the same)
    mavlink.tlog    every MAVLink message in and out (:mod:`autopilot.logs.tlog`: 8-byte big-endian µs
                    timestamp + raw packet; pymavlink's ``mavlogdump.py`` and ``mavlink_connection`` read it)
    cycles.npy      the per-cycle controller log while the run goes (append-only journal)
    autopilot.npz   the per-cycle controller log of a finished run (:mod:`autopilot.logs.cycle_log`,
                    schema ``autopilot_cycles`` version 1); replaces ``cycles.npy``
    can.blf         CAN frames in and out, when CAN is used (:mod:`autopilot.logs.can_log`)
    summary.json    the run's summary; written last, so its absence means the autopilot did not end
                    normally (killed, crashed)
    truth.npz       demo only: the HIL plant's ground truth (:mod:`hil_plant.truth_log`)
    plant.log       demo only: the plant's stderr

Durability: the tlog, the journal and the CAN log are flushed at least once per
second of wall time and every 100 cycles (:class:`~autopilot.logs.recorder.RunRecorder`),
each with whole-record writes; JSON files are replaced atomically. A kill loses at
most the last second, and what is left opens with :func:`~autopilot.logs.run_dir.open_run_dir`,
:func:`~autopilot.logs.cycle_log.load_cycles` and :func:`~autopilot.logs.tlog.read_tlog`
(which drop a cut last record), and ``autopilot replay`` replays it as far as it goes.

Modules: :mod:`~autopilot.logs.tlog` (tlog framing, writer, robust reader),
:mod:`~autopilot.logs.cycle_log` (schema, in-memory log, journal, reader),
:mod:`~autopilot.logs.recorder` (stamping clock, recording link, the run directory's writer),
:mod:`~autopilot.logs.run_dir` (where runs go, ``autopilot run``'s configuration, reading a run directory),
:mod:`~autopilot.logs.can_log` (the CAN log hook), :mod:`~autopilot.logs.audit` (what a foreign log offers).
Replay itself is :mod:`autopilot.replay.run` with :mod:`autopilot.replay.link`.
"""
