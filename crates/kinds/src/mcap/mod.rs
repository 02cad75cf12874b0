//! `mcap`: records its input's points, the boxes of the nearest cluster node upstream
//! and the poses of the nearest mapper upstream into an MCAP file, with the same
//! topics and schemas the `foxglove` node serves, so Foxglove opens it as it would the
//! live graph.
//!
//! The file is written as `.NAME.mcap.tmp` beside `NAME.mcap` and renamed when the node
//! stops (SIGTERM, Ctrl-C, the end of a replay) with the summary written: a file under
//! the final name is always complete. A recorder killed before that leaves the
//! temporary file; the next start moves it to `NAME.mcap.partial` (`mcap recover` makes
//! a readable file of its finished chunks) instead of overwriting it.
//!
//! Log and publish times are the frame's sensor time (`last_point_ns`), so a replayed
//! capture plays back at the pace it was recorded at.

mod params;
pub use params::*;

// Its parameters are always built, so `lidarflow check` reads the table of every kind;
// the stage, which needs the Foxglove SDK's schemas, only with the `viewer` feature.
#[cfg(feature = "viewer")]
mod stage;
#[cfg(feature = "viewer")]
pub use stage::*;
