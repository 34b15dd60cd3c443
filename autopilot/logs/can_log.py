"""The run's CAN log: every frame in and out, in python-can's BLF format (``can.blf``).

Written through ``can.Logger`` (a ``can.io.BLFWriter``), read back with
``can.LogReader(path)`` or Vector's tools. The hook for the CAN adapters is
:meth:`CanLog.log`; get the run's instance from
:meth:`autopilot.logs.recorder.RunRecorder.can_log` and call it for every frame
the adapter sends or receives::

    can_log = recorder.can_log()          # opened on first use
    can_log.log(msg)                      # msg: can.Message; its timestamp as is
    can_log.log(msg, stamp_ns=now_ns)     # or stamped with the loop clock (ns), like the tlog

:class:`CanLog` is also a ``can.Listener`` (``on_message_received``), so it can be
given to a ``can.Notifier``. Frames are buffered; the recorder flushes them with
the tlog (at least once per second), so a kill loses at most the last second.
Timestamps are seconds since the Unix epoch: ``stamp_ns`` is mapped with the
same offset as the tlog's (``config.json`` → ``recording.tlog_epoch_offset_us``).
"""
from __future__ import annotations

import threading
from pathlib import Path

import can

__all__ = ["CanLog"]


class CanLog(can.Listener):
    """Append CAN frames to ``path`` (``.blf``; ``.asc`` also works: ``can.Logger`` picks by suffix)."""

    def __init__(self, path: str | Path, epoch_offset_us: int = 0):
        self.path = Path(path)
        self.epoch_offset_us = int(epoch_offset_us)
        self._writer = can.Logger(str(self.path))
        self._lock = threading.Lock()  # the CAN adapter may log from its receive thread
        self.frames = 0

    def log(self, msg: can.Message, stamp_ns: int | None = None) -> None:
        """Record one frame; with ``stamp_ns`` (loop clock) its timestamp is set from it."""
        if stamp_ns is not None:
            msg = can.Message(timestamp=(self.epoch_offset_us * 1000 + int(stamp_ns)) / 1e9,
                              arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                              is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                              dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd, is_rx=msg.is_rx,
                              channel=msg.channel, bitrate_switch=msg.bitrate_switch,
                              error_state_indicator=msg.error_state_indicator)
        with self._lock:
            self._writer.on_message_received(msg)
            self.frames += 1

    def on_message_received(self, msg: can.Message) -> None:
        self.log(msg)

    def flush(self) -> None:
        """Write the buffered frames (a BLF container) to the file."""
        with self._lock:
            w = self._writer
            f = getattr(w, "file", None)
            if hasattr(w, "_flush"):  # BLFWriter keeps frames until a container is full
                w._flush()
                if hasattr(w, "_write_header") and f is not None and f.seekable():
                    # and the header (start time, size) is only written by stop(): write it now, as stop() does,
                    # so that a killed run's log has absolute timestamps
                    end = f.tell()
                    f.seek(0)
                    w._write_header(end)
                    f.seek(end)
            if f is not None:
                f.flush()

    def stop(self) -> None:
        with self._lock:
            self._writer.stop()

    close = stop
