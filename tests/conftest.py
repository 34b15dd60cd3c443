"""Pin numpy's and OpenBLAS's kernels before numpy loads, so that the golden runs replay bit for bit on any
x86-64 machine with AVX2 (see autopilot/logs/numerics.py). Subprocesses the tests start inherit it."""
import sys

from autopilot.logs.numerics import pin_kernels

if "numpy" in sys.modules:  # a plugin loaded numpy first: the pin would not take effect in this process
    raise RuntimeError("numpy was imported before tests/conftest.py could pin its kernels")
pin_kernels()
