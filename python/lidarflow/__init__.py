"""Python stages for lidarflow graphs.

A stage is a class with ``__init__(self, params)`` (``params``: the node's own keys
from the graph file, as a dict) and one of ``process(frame, out)`` (a `Transform`),
``consume(frame)`` (a `Sink`) or ``produce(out)`` (a `Source`), plus an optional
``finish()``. ``lidarflow.run(MyStage)`` is the whole program: the Rust node SDK runs
it, with the ``ready`` handshake, budgets, stats, stop requests and restarts of any
lidarflow node. Import ``lidarflow`` before libraries that start threads at import.

``frame.points`` is a numpy structured array (`POINT_DTYPE`) that is a view of the
shared-memory sample, not a copy, valid during the call: copy what you keep
(``numpy.array(frame.points)``). ``out.view(n)`` is a writable, zeroed view of the first ``n``
places of the loaned output sample; the frame sent holds the ``n`` points written there
(``out.write(points)`` copies an array in, once). Raise `FrameFailed` to fail one frame
(counted); any other exception ends the node, which the launcher restarts as its
``restart`` says. A ``ValueError``, ``KeyError``, ``TypeError`` or `ConfigError` in
``__init__`` is a configuration error: the graph stops with status 2 and the message;
any other exception there is a failure to start, restarted like a crash. A view of the
output kept past the call ends the node (it would write into a frame already sent).
"""

from __future__ import annotations

import os
import signal
import sys

if os.environ.get("LIDARFLOW_NODE_SPEC"):
    # Under the launcher, stop requests are read from a signalfd by the SDK (`run`):
    # block SIGINT and SIGTERM now, so every thread started from here on (a BLAS pool, a
    # data loader) inherits the mask, and none is killed by a SIGTERM or swallows it.
    # Import lidarflow before libraries that start threads at import.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
from typing import NamedTuple, Optional

import numpy as np

from . import _lidarflow

__all__ = [
    "POINT_DTYPE",
    "ConfigError",
    "Frame",
    "FrameFailed",
    "Header",
    "LABEL_GROUND",
    "LABEL_NOT_GROUND",
    "Output",
    "Sink",
    "Source",
    "Transform",
    "log",
    "nap",
    "run",
    "stopping",
]

#: One point, as `lidarflow_cloud::Point` lays it out (24 bytes, little-endian).
POINT_DTYPE = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "ring", "return", "time_ns", "cluster", "label", "sensor"],
        "formats": ["<f4", "<f4", "<f4", "<u2", "u1", "u1", "<u4", "<u2", "u1", "u1"],
        "offsets": [0, 4, 8, 12, 14, 15, 16, 20, 22, 23],
        "itemsize": 24,
    }
)
#: A point as an opaque 24-byte record, for whole-record copies.
_RECORD = np.dtype((np.void, POINT_DTYPE.itemsize))


def _check_layout() -> None:
    """POINT_DTYPE against the wire contract's point layout (`lidarflow_node::contract`)."""
    ours = [(name, POINT_DTYPE.fields[name][1], POINT_DTYPE.fields[name][0].itemsize) for name in POINT_DTYPE.names]
    if POINT_DTYPE.itemsize != _lidarflow.POINT_BYTES or ours != [tuple(f) for f in _lidarflow.POINT_LAYOUT]:
        raise ImportError(f"lidarflow: POINT_DTYPE {ours} is not the SDK's point layout {_lidarflow.POINT_LAYOUT}")


_check_layout()


#: Values of a point's ``label`` that the ground stage writes.
LABEL_GROUND = _lidarflow.LABEL_GROUND
LABEL_NOT_GROUND = _lidarflow.LABEL_NOT_GROUND


class ConfigError(ValueError):
    """Raised by a stage's ``__init__`` for a parameter it refuses: the graph stops with
    exit status 2 and the message (so do ``ValueError``, ``KeyError`` and ``TypeError``;
    any other exception there is a failure to start, restarted like a crash)."""


class FrameFailed(Exception):
    """Raised by a stage to fail this one frame: counted in the node's errors, the node
    goes on."""


class Header(NamedTuple):
    """A frame's header: its number and times (ns; point times on the realtime clock,
    ``source_complete_ns`` on the monotonic one)."""

    sequence: int
    first_point_ns: int
    last_point_ns: int
    source_complete_ns: int
    flags: int


class Frame(NamedTuple):
    """An input frame: its points, in place in shared memory (read-only), and header."""

    points: np.ndarray
    header: Header


class Output:
    """The loaned output sample of one frame: ``capacity`` places (the topic's
    ``max_points``)."""

    __slots__ = ("_places", "capacity", "count")

    def __init__(self, raw, capacity: int):
        self._places = raw
        self.capacity = capacity
        self.count = 0

    def view(self, n: int) -> np.ndarray:
        """A writable view of the first ``n`` places, zeroed (a stage may set some
        fields only); the frame holds these ``n``."""
        places = self._places_view(n)
        places[...] = 0
        return places

    def _places_view(self, n: int) -> np.ndarray:
        # The loaned places as they are: an earlier frame's points (the loan does not
        # clear them), for `write` and `keep`, which overwrite whole records.
        if not 0 <= n <= self.capacity:
            raise ValueError(f"{n} points do not fit the frame's {self.capacity} places (max_points)")
        self.count = n
        if n == 0:
            return np.empty(0, POINT_DTYPE)
        return np.frombuffer(self._places, POINT_DTYPE, count=n)

    def write(self, points: np.ndarray) -> np.ndarray:
        """Copies ``points`` (a `POINT_DTYPE` array) into the sample, as the frame;
        returns the written places (to change fields in place)."""
        places = self._places_view(len(points))
        places[...] = points
        return places

    def keep(self, points: np.ndarray, mask: np.ndarray) -> int:
        """Writes the ``points`` where ``mask`` is true into the sample, once, as the
        frame; returns how many. Copies whole 24-byte records by index, straight into
        the sample (20x faster than ``np.compress`` on the structured array, which
        copies field by field, and with no temporary copy of the points)."""
        if len(mask) != len(points):
            raise ValueError(f"the mask has {len(mask)} entries for {len(points)} points")
        index = np.flatnonzero(mask)
        # mode="clip": the indices are in range, and numpy then writes `out` directly
        # (mode="raise" would buffer the whole result first).
        np.take(points.view(_RECORD), index, out=self._places_view(len(index)).view(_RECORD), mode="clip")
        return len(index)


class Transform:
    """A stage that turns each frame into one output frame: ``process(frame, out)``
    writes ``out`` (or returns an array, copied in)."""

    #: The keys the stage takes (None: any). A key of the node's table outside them is
    #: reported as ``graph.toml:LINE:COLUMN: unknown key ...; did you mean ...?`` and
    #: the graph exits 2.
    keys: Optional[tuple] = None

    def __init__(self, params: dict):
        self.params = params

    def process(self, frame: Frame, out: Output):  # pragma: no cover - the stage's
        raise NotImplementedError

    def finish(self) -> None:
        """Called once at the stop."""


class Sink:
    """A stage that reads frames and publishes nothing: ``consume(frame)``."""

    keys: Optional[tuple] = None

    def __init__(self, params: dict):
        self.params = params

    def consume(self, frame: Frame) -> None:  # pragma: no cover
        raise NotImplementedError

    def finish(self) -> None:
        """Called once at the stop (flush files here)."""


class Source:
    """A stage that makes frames on its own clock: ``produce(out)`` writes the next
    frame and returns True to send it, None when there is nothing yet (wait with
    `nap`, at most about 0.1 s, so stops stay prompt), or False when it has ended."""

    keys: Optional[tuple] = None

    def __init__(self, params: dict):
        self.params = params

    def produce(self, out: Output):  # pragma: no cover
        raise NotImplementedError

    def finish(self) -> None:
        """Called once when the source stops."""


def _points(raw, point_bytes: int) -> np.ndarray:
    n = len(memoryview(raw)) // point_bytes
    if n == 0:
        return np.empty(0, POINT_DTYPE)
    return np.frombuffer(raw, POINT_DTYPE, count=n)


class _Runner:
    """What the Rust SDK calls: turns its buffers into numpy views for the stage."""

    def __init__(self, stage):
        self.stage = stage

    def process(self, raw_in, header, raw_out, capacity, point_bytes):
        out = Output(raw_out, capacity)
        result = self.stage.process(Frame(_points(raw_in, point_bytes), Header(*header)), out)
        if result is not None:
            out.write(result)
        return out.count

    def consume(self, raw_in, header, _raw_out, _capacity, point_bytes):
        self.stage.consume(Frame(_points(raw_in, point_bytes), Header(*header)))

    def produce(self, raw_out, _header, capacity, _point_bytes):
        out = Output(raw_out, capacity)
        sent = self.stage.produce(out)
        if sent is None:
            return None
        return out.count if sent else -1

    def finish(self):
        finish = getattr(self.stage, "finish", None)
        if finish is not None:
            finish()


class _Adapter:
    FrameFailed = FrameFailed

    def __init__(self, stage_class):
        self.stage_class = stage_class

    def keys(self):
        keys = getattr(self.stage_class, "keys", None)
        return None if keys is None else [str(k) for k in keys]

    def build(self, params):
        return _Runner(self.stage_class(params))


def _shape(stage_class) -> str:
    for name, method in (("transform", "process"), ("sink", "consume"), ("source", "produce")):
        if callable(getattr(stage_class, method, None)) and not (
            getattr(stage_class, method, None) in (Transform.process, Sink.consume, Source.produce)
        ):
            return name
    raise TypeError(f"{stage_class.__name__} has none of process(frame, out), consume(frame), produce(out)")


def run(stage_class) -> None:
    """Runs ``stage_class`` as this program's node and exits with the node's status."""
    sys.exit(_lidarflow.run(_shape(stage_class), _Adapter(stage_class)))


def log(message: str, level: str = "info") -> None:
    """Logs through the node's log (``LIDARFLOW_LOG``, JSON output), with its name."""
    _lidarflow.log(level, message)


def nap(seconds: float) -> bool:
    """Sleeps up to ``seconds``; False once a stop request has come."""
    return _lidarflow.nap(seconds)


def stopping() -> bool:
    """True once a stop request has come."""
    return _lidarflow.stopping()
