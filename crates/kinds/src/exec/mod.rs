//! `kind = "exec"`: a program of the user's own as a node. `lidarflow node` replaces
//! itself with the program (same pid, process group and parent-death signal), so no
//! stage of this crate runs it.

mod params;
pub use params::*;

use crate::Stage;

/// An `exec` node's registry entry: `lidarflow node` execs the program before this.
pub(crate) fn start(_stage: &mut Stage<'_>) -> anyhow::Result<()> {
    anyhow::bail!("an `exec` node runs its own program")
}
