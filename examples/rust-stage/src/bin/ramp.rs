//! A source of your own: a vertical column of points from -3 m to +3 m, `rate_hz` frames
//! a second (the `Source` half of the "Write your own stage" example).

use std::process::ExitCode;
use std::time::Duration;

use lidarflow_node::clock::{monotonic_ns, realtime_ns};
use lidarflow_node::{
    self as node, BoxError, Build, ConfigError, Context, Frames, Point, Produced, Source,
};
use serde::Deserialize;

/// The node's parameters.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Points per frame, spread evenly over the column.
    points: usize,
    /// Frames per second.
    rate_hz: f64,
}

/// Makes one column per period.
struct Ramp {
    points: usize,
    period_ns: u64,
    next_ns: u64,
}

impl Build for Ramp {
    type Params = Params;

    fn new(params: Params, ctx: &mut Context) -> Result<Self, BoxError> {
        if !(params.rate_hz.is_finite() && (0.1..=100.0).contains(&params.rate_hz)) {
            return Err(ConfigError::new(format!(
                "`rate_hz` ({}) must be within 0.1-100",
                params.rate_hz
            ))
            .into());
        }
        let max = ctx.spec.topic.max_points;
        if params.points == 0 || params.points > max {
            return Err(ConfigError::new(format!(
                "`points` ({}) must be within 1-{max} (the node's `max_points`)",
                params.points
            ))
            .into());
        }
        let period_ns = (1e9 / params.rate_hz) as u64;
        Ok(Self {
            points: params.points,
            period_ns,
            next_ns: monotonic_ns() + period_ns,
        })
    }
}

impl Source for Ramp {
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let now = monotonic_ns();
        if now < self.next_ns {
            // Sleep in short naps, so a stop request is seen at once.
            ctx.nap(Duration::from_nanos(self.next_ns - now).min(node::WAKE_CHECK));
            return Ok(Produced::Continue);
        }
        self.next_ns = (self.next_ns + self.period_ns).max(now);
        let step_m = 6.0 / self.points as f32;
        for i in 0..self.points {
            frames.push(Point::at(4.0, 0.0, -3.0 + i as f32 * step_m));
        }
        let header = frames.header_mut();
        header.first_point_ns = realtime_ns();
        header.last_point_ns = header.first_point_ns;
        Ok(Produced::Frame)
    }
}

fn main() -> ExitCode {
    node::run::<node::AsSource<Ramp>>()
}
