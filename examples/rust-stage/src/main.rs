//! A lidarflow stage of your own: keeps the points within a height band.
//!
//! Built on the node SDK (`lidarflow-node`) alone. `graphs/rust-stage.toml` runs it as
//! `sim://street -> band -> record`: build it with `cargo build --release`, then
//! `lidarflow run graphs/rust-stage.toml`.

use std::process::ExitCode;

use lidarflow_node::{self as node, BoxError, ConfigError, Context, Frame, Output, Transform};
use serde::Deserialize;

/// The node's parameters: the keys of its table in the graph file, besides the ones
/// every node has (`kind`, `input`, `budget_ms`, ...) and `command`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Lowest height kept, metres (sensor frame, z up).
    min_z_m: f32,
    /// Highest height kept, metres.
    max_z_m: f32,
}

/// Keeps the points whose height is within `[min_z_m, max_z_m]`.
struct HeightBand {
    min_z_m: f32,
    max_z_m: f32,
}

impl Transform for HeightBand {
    type Params = Params;

    fn new(params: Params, _ctx: &mut Context) -> Result<Self, BoxError> {
        // NaN compares as nothing, so it is refused too.
        if params.min_z_m.partial_cmp(&params.max_z_m) != Some(std::cmp::Ordering::Less) {
            return Err(ConfigError::new(format!(
                "`min_z_m` ({}) must be below `max_z_m` ({})",
                params.min_z_m, params.max_z_m
            ))
            .into());
        }
        Ok(Self {
            min_z_m: params.min_z_m,
            max_z_m: params.max_z_m,
        })
    }

    fn process(
        &mut self,
        _ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        // The input is read in place in the producer's shared memory; each kept point
        // is written once, straight into the loaned output sample.
        for point in input.points() {
            if (self.min_z_m..=self.max_z_m).contains(&point.z) {
                output.push(*point);
            }
        }
        Ok(())
    }
}

fn main() -> ExitCode {
    node::run::<node::AsTransform<HeightBand>>()
}
