//! A sink of your own: checks that every point it reads lies within a height band and,
//! when the node stops, writes what it saw to `summary` (the `Sink` half of the "Write
//! your own stage" example).

use std::path::PathBuf;
use std::process::ExitCode;

use lidarflow_node::{self as node, BoxError, Build, Context, Frame, Sink};
use serde::Deserialize;

/// The node's parameters.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Lowest height allowed, metres.
    min_z_m: f32,
    /// Highest height allowed, metres.
    max_z_m: f32,
    /// File the counts are written to at the stop (relative to the working folder).
    summary: PathBuf,
}

/// Counts frames, points and points outside the band.
struct BandCheck {
    params: Params,
    frames: u64,
    points: u64,
    outside: u64,
}

impl Build for BandCheck {
    type Params = Params;

    fn new(params: Params, _ctx: &mut Context) -> Result<Self, BoxError> {
        Ok(Self {
            params,
            frames: 0,
            points: 0,
            outside: 0,
        })
    }
}

impl Sink for BandCheck {
    fn consume(&mut self, _ctx: &mut Context, input: &Frame) -> Result<(), BoxError> {
        let band = self.params.min_z_m..=self.params.max_z_m;
        let outside = input
            .points()
            .iter()
            .filter(|p| !band.contains(&p.z))
            .count();
        self.frames += 1;
        self.points += input.points().len() as u64;
        self.outside += outside as u64;
        if outside > 0 {
            // Counted as a failed frame in the launcher's table.
            return Err(format!("{outside} point(s) outside the band").into());
        }
        Ok(())
    }

    fn finish(&mut self, ctx: &mut Context) {
        let text = format!(
            "frames {} points {} outside {}\n",
            self.frames, self.points, self.outside
        );
        if let Err(e) = std::fs::write(&self.params.summary, text) {
            node::tracing::warn!(
                "[{}] cannot write {}: {e}",
                ctx.name(),
                self.params.summary.display()
            );
        }
    }
}

fn main() -> ExitCode {
    node::run::<node::AsSink<BandCheck>>()
}
