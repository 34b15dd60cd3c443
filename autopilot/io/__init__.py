"""I/O adapters behind small interfaces (STYLE habit 11).

:mod:`autopilot.io.mavlink_link`: a MAVLink link over pymavlink ``mavutil``
connection strings (UDP, TCP, serial) and an in-memory fake with the same
interface for tests.
"""
