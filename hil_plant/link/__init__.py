"""The plant's links: MAVLink to the autopilot (:mod:`~hil_plant.link.vehicle_link`) and its CAN side (ESC nodes, the bus)."""
