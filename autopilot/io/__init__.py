"""I/O adapters behind small interfaces (docs/design.md §7 habit 11).

:mod:`autopilot.io.mavlink_link`: a MAVLink link over pymavlink ``mavutil``
connection strings (UDP, TCP, serial) and an in-memory fake with the same
interface for tests.
"""
