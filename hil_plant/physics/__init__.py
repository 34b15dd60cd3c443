"""The plant's physics: rigid-body dynamics, disturbances, sensors, thrusters, and the plant built from a scenario."""
