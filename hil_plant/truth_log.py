"""Ground-truth log of the HIL plant: one row per control period (schema ``hil_truth/1``).

Written as ``truth.npz`` (numpy ``savez``; arrays, plus ``schema`` and a JSON
``meta`` string) into the run directory when the plant stops (end of run,
SIGTERM, SIGINT, peer loss or divergence; not on SIGKILL). Columns:

========== ========= ==========================================================
key        shape     meaning
========== ========= ==========================================================
t          (N,)      plant time of the sensor frame (s)
x          (N, 13)   true state ``[η1 NED m, q w-x-y-z, v1 body m/s, v2 body rad/s]`` at t
eta_d      (N, 3)    the scenario's reference at t (NED, m)
thrust_N   (N, n)    thrust of each thruster at t (N; the plant's own thruster order)
command    (N, n)    normalised command applied for the period after t (0 when stopped)
armed      (N,)      vehicle armed during that period
sent_ns    (N,)      CLOCK_MONOTONIC when the frame was sent (ns; system-wide on Linux)
cmd_rx_ns  (M,)      CLOCK_MONOTONIC at each HIL_ACTUATOR_CONTROLS received (ns)
========== ========= ==========================================================
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["TruthLog", "load_truth"]

SCHEMA = "hil_truth/1"


class TruthLog:
    def __init__(self, n_thrusters: int, meta: dict):
        self.meta = dict(meta)
        self._cols = {"t": 1, "x": 13, "eta_d": 3, "thrust_N": n_thrusters, "command": n_thrusters, "armed": 1,
                      "sent_ns": 1}
        self._cap = 1024
        self._a = {k: np.zeros((self._cap, w)) for k, w in self._cols.items()}
        self.n = 0
        self.cmd_rx_ns: list[int] = []

    def append(self, t: float, x: np.ndarray, eta_d: np.ndarray, thrust_N: np.ndarray, sent_ns: int) -> int:
        """Start the row of frame time ``t``; the command and arming are filled in by :meth:`set_command`."""
        if self.n == self._cap:
            self._cap *= 2
            for k, a in self._a.items():
                b = np.zeros((self._cap, a.shape[1]))
                b[: self.n] = a
                self._a[k] = b
        i = self.n
        a = self._a
        a["t"][i, 0] = t
        a["x"][i] = x
        a["eta_d"][i] = eta_d
        a["thrust_N"][i] = thrust_N
        a["sent_ns"][i, 0] = sent_ns
        self.n += 1
        return i

    def set_command(self, u: np.ndarray | None, armed: bool) -> None:
        """The command applied after the latest row (None = thrusters stopped)."""
        if self.n:
            self._a["command"][self.n - 1] = 0.0 if u is None else u
            self._a["armed"][self.n - 1, 0] = float(armed)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: (a[: self.n, 0] if a.shape[1] == 1 else a[: self.n]).copy() for k, a in self._a.items()}
        out["armed"] = out["armed"].astype(bool)
        out["sent_ns"] = out["sent_ns"].astype(np.int64)
        out["cmd_rx_ns"] = np.array(self.cmd_rx_ns, dtype=np.int64)
        return out

    def save(self, path: str | Path) -> Path:
        """Write atomically (a temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, schema=SCHEMA, meta=json.dumps(self.meta), **self.arrays())
        os.replace(tmp, path)
        return path


def load_truth(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` from a ``truth.npz``; raises ValueError on another schema."""
    with np.load(path, allow_pickle=False) as z:
        schema = str(z["schema"])
        if schema != SCHEMA:
            raise ValueError(f"{path}: schema {schema!r}, expected {SCHEMA!r}")
        arrays = {k: z[k] for k in z.files if k not in ("schema", "meta")}
        meta = json.loads(str(z["meta"]))
    return arrays, meta
