"""The autopilot as a MAVLink component a ground station talks to: who we are on the link
(:mod:`autopilot.gcs.identity`), what we send (:mod:`autopilot.gcs.telemetry`), what we obey
(:mod:`autopilot.gcs.commands`). Pure: no clock, no socket; docs/ground-station.md says how it fits."""
