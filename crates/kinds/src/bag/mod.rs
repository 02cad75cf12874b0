//! `bag`: play a ROS 2 bag's `sensor_msgs/msg/PointCloud2` topic (rosbag2 `.db3` or
//! `.mcap`) as frames, one per cloud, at the recorded pace (the messages' receive
//! times) times `speed`, or as fast as the graph takes them (`speed = "max"`). Each
//! cloud's points are taken by field name as `ros2_in` takes them (any driver's layout,
//! empty pixels skipped, the first point time the earliest point's). A bag whose topic
//! is of another type stops the graph (status 2) with a message that says what it
//! holds; a message that is not a readable cloud is counted as a bad packet and skipped.
//!
//! The storage libraries hand each message out as a new buffer: one allocation per
//! cloud, and the field list's, none per point.

mod params;
pub use params::*;

use lidarflow_node::{BoxError, ConfigError, Context, Frames, Produced, Source};
use lidarflow_pcap::Pacer;
use lidarflow_profile::clock::monotonic_ns;
use lidarflow_rosbag::TopicReader;

use crate::sources::{check_topic_type, pacer_speed, replay_start, send_cloud, wait_until_due};
use crate::Stage;

/// The type a `bag` node's topic must have.
const POINT_CLOUD2: &str = lidarflow_ros2msg::rmw_zenoh::POINT_CLOUD2.name;

/// A `bag` source.
pub struct BagPlayer<'g> {
    params: &'g BagParams,
    /// The open bag; `None` before the first call.
    reader: Option<TopicReader>,
    pacer: Pacer,
    start_ns: u64,
    /// Clouds sent since the bag was (re)opened, and in all.
    pass_clouds: u64,
    clouds: u64,
}

impl<'g> BagPlayer<'g> {
    /// The player of a node with `params`.
    pub fn new(params: &'g BagParams) -> anyhow::Result<Self> {
        Ok(Self {
            params,
            reader: None,
            pacer: Pacer::new(pacer_speed(params.speed)?),
            start_ns: 0,
            pass_clouds: 0,
            clouds: 0,
        })
    }

    /// Opens the bag: the first time at the graph's shared replay start (several
    /// sources of one drive start together), again at the end of a loop now.
    fn open(&mut self) -> anyhow::Result<&mut TopicReader> {
        let reader = TopicReader::open(&self.params.path, &self.params.topic)?;
        self.pacer = Pacer::new(pacer_speed(self.params.speed)?);
        self.start_ns = match self.reader {
            None => replay_start(&self.params.path),
            Some(_) => monotonic_ns(),
        };
        self.pass_clouds = 0;
        Ok(self.reader.insert(reader))
    }
}

/// An error when the topic's type (once known) is not PointCloud2 (a `ConfigError`:
/// the graph stops with status 2).
fn check_type(reader: &TopicReader, topic: &str) -> Result<(), ConfigError> {
    check_topic_type(reader, topic, &[POINT_CLOUD2])
}

impl Source for BagPlayer<'_> {
    /// Sends the next cloud when it is due.
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let topic = &self.params.topic;
        let reader = match &mut self.reader {
            Some(reader) => reader,
            None => self.open()?,
        };
        check_type(reader, topic)?;
        let Some(message) = reader.next_message()? else {
            // A pass without one cloud would loop forever: end.
            if !self.params.looping || self.pass_clouds == 0 {
                return Ok(Produced::End);
            }
            self.open()?;
            return Ok(Produced::Continue);
        };
        check_type(reader, topic)?;
        if !wait_until_due(ctx, &mut self.pacer, self.start_ns, message.time_ns) {
            return Ok(Produced::End);
        }
        if send_cloud(ctx, frames, &message.data, monotonic_ns(), topic) {
            self.clouds += 1;
            self.pass_clouds += 1;
        }
        Ok(Produced::Continue)
    }

    /// Logs what was played.
    fn finish(&mut self, ctx: &mut Context) {
        tracing::info!(
            "[{}] {} clouds from {}",
            ctx.name(),
            self.clouds,
            self.params.path.display()
        );
    }
}

/// Runs a `bag` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let player = BagPlayer::new(stage.params::<BagParams>()?)?;
    Ok(lidarflow_node::run_source(stage.as_mut(), player)?)
}
