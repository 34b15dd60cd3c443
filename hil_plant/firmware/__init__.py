"""Firmware emulation: how ArduSub and PX4 treat each output route's messages (the plant's personalities)."""
