#!/usr/bin/env python3
"""A lidarflow stage in Python: keeps the points within a height band.

The same job as the Rust example (examples/rust-stage), so the two can be timed side
by side (bench/python-stage/run.sh). `graphs/python-stage.toml` runs it as
`sim://street -> band -> record`; install the package first: `pip install ./python`.
"""

import lidarflow as lf  # first: it readies the process's signals for the SDK
import numpy as np


class HeightBand(lf.Transform):
    """Keeps the points whose height is within [min_z_m, max_z_m]."""

    # Any other key of the node's table is reported at its line and column.
    keys = ("min_z_m", "max_z_m")

    def __init__(self, params):
        missing = [k for k in self.keys if k not in params]
        if missing:
            raise ValueError(f"missing key(s) {missing}")
        # float32, as the points: the comparison is the Rust example's, bit for bit.
        self.min_z_m = np.float32(params["min_z_m"])
        self.max_z_m = np.float32(params["max_z_m"])
        if not self.min_z_m < self.max_z_m:
            raise ValueError(
                f"`min_z_m` ({params['min_z_m']}) must be below `max_z_m` ({params['max_z_m']})"
            )

    def process(self, frame, out):
        # `frame.points` is a view of the producer's shared-memory sample; the kept
        # points are written once, straight into the loaned output sample.
        z = frame.points["z"]
        keep = (z >= self.min_z_m) & (z <= self.max_z_m)
        out.keep(frame.points, keep)


if __name__ == "__main__":
    lf.run(HeightBand)
