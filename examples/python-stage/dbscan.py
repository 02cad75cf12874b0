#!/usr/bin/env python3
"""A lidarflow stage that calls scikit-learn on the shared-memory frame: DBSCAN clusters
of the obstacle points, the kind of prototype Python is for.

Every point goes through, written once into the loaned output; the points the ground
stage did not call ground get a `cluster` id (1, 2, ...; 0 is ground or noise), which
`foxglove` colours and `record` keeps. `graphs/python-dbscan.toml` runs it after the
built-in filter and ground stages. Needs scikit-learn (`pip install scikit-learn`).
"""

import lidarflow as lf  # first: it readies the process's signals for the SDK
import numpy as np
from sklearn.cluster import DBSCAN


class Dbscan(lf.Transform):
    """DBSCAN (`eps_m`, `min_points`) on x, y, z of the points not labelled ground."""

    keys = ("eps_m", "min_points")

    def __init__(self, params):
        self.eps_m = float(params.get("eps_m", 0.5))
        self.min_points = int(params.get("min_points", 8))
        if not self.eps_m > 0 or self.min_points < 1:
            raise ValueError("`eps_m` must be above 0 and `min_points` at least 1")

    def process(self, frame, out):
        points = frame.points
        view = out.write(points)  # the output's one write: every point, in the loaned sample
        view["cluster"] = 0
        obstacles = np.flatnonzero(points["label"] != lf.LABEL_GROUND)
        if len(obstacles) < self.min_points:
            return
        xyz = np.column_stack([points[axis][obstacles] for axis in ("x", "y", "z")])
        labels = DBSCAN(eps=self.eps_m, min_samples=self.min_points).fit_predict(xyz)
        view["cluster"][obstacles] = np.where(labels >= 0, labels + 1, 0)


if __name__ == "__main__":
    lf.run(Dbscan)
