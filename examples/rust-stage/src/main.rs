//! A lidarflow stage of your own: keeps the points within a height band.
//!
//! Built on the node SDK (`lidarflow-node`) alone. `graphs/rust-stage.toml` runs it as
//! `sim://street -> band -> record`: build it with `cargo build --release`, then
//! `lidarflow run graphs/rust-stage.toml`.

use std::process::ExitCode;

use lidarflow_node::{
    self as node, BoxError, Build, ConfigError, Context, Frame, Output, Transform,
};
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

impl Build for HeightBand {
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
}

impl Transform for HeightBand {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use lidarflow_node::testing::{allocations_in, in_shared_memory, TransformHarness};
    use lidarflow_node::Point;

    use super::*;

    #[global_allocator]
    static GLOBAL: lidarflow_node::testing::CountingAllocator =
        lidarflow_node::testing::CountingAllocator;

    /// The example stage, watched: what each call allocated and where it read and wrote.
    struct Probe {
        band: HeightBand,
        allocations: u64,
        input_at: *const u8,
        output_at: *const u8,
    }

    impl Build for Probe {
        type Params = Params;

        fn new(params: Params, ctx: &mut Context) -> Result<Self, BoxError> {
            Ok(Self {
                band: HeightBand::new(params, ctx)?,
                allocations: 0,
                input_at: std::ptr::null(),
                output_at: std::ptr::null(),
            })
        }
    }

    impl Transform for Probe {
        fn process(
            &mut self,
            ctx: &mut Context,
            input: &Frame,
            output: &mut Output<'_>,
        ) -> Result<(), BoxError> {
            self.input_at = input.points().as_ptr().cast();
            self.output_at = output.spare_mut().as_ptr().cast();
            let mut result = Ok(());
            self.allocations += allocations_in(|| result = self.band.process(ctx, input, output));
            result
        }
    }

    /// A column of points from z = -3 m to +3 m, 1 cm apart.
    fn column() -> Vec<Point> {
        (0..600)
            .map(|i| Point::at(5.0, 0.0, -3.0 + i as f32 * 0.01))
            .collect()
    }

    #[test]
    fn keeps_the_band_reading_and_writing_shared_memory_without_allocating() {
        let mut harness = TransformHarness::new(1000).unwrap();
        let params = Params {
            min_z_m: -1.0,
            max_z_m: 1.5,
        };
        let mut stage = Probe::new(params, harness.context()).unwrap();
        let input = column();
        let expected: Vec<Point> = input
            .iter()
            .filter(|p| (-1.0..=1.5).contains(&p.z))
            .copied()
            .collect();
        assert!(expected.len() > 200 && expected.len() < input.len());
        for frame in 0..50 {
            harness.send(&input).unwrap();
            assert!(harness.step(&mut stage).unwrap(), "frame {frame} arrived");
            let out = harness.output().unwrap().expect("an output frame");
            assert_eq!(out.points(), &expected[..], "frame {frame}");
            assert_eq!(out.header().sequence, frame);
            // No copy of the input: the stage read the producer's sample in place and
            // wrote into its loaned sample, both in /dev/shm, not in this heap.
            assert!(in_shared_memory(stage.input_at), "input read from a copy");
            assert!(
                in_shared_memory(stage.output_at),
                "output written to a copy"
            );
            if frame == 9 {
                stage.allocations = 0; // steady state from here on
            }
        }
        assert_eq!(
            stage.allocations, 0,
            "allocations in 40 steady-state frames"
        );
    }

    #[test]
    fn refuses_an_empty_band_as_a_configuration_error() {
        let mut harness = TransformHarness::new(10).unwrap();
        let params = Params {
            min_z_m: 1.0,
            max_z_m: f32::NAN,
        };
        let error = match HeightBand::new(params, harness.context()) {
            Err(error) => error,
            Ok(_) => panic!("a NaN bound was accepted"),
        };
        assert!(error.is::<ConfigError>(), "{error}");
    }
}
