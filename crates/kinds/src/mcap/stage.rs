//! The stage of `mcap`'s folder (its node at work): built with the `viewer` feature.

use super::params::*;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ::mcap::records::MessageHeader;
use anyhow::Context as _;
use lidarflow_bus::Frame;
use lidarflow_foxglove::{
    boxes_topic, points_topic, trajectory_topic, BoxEncoder, MessageKind, MountEncoder,
    PointCloudEncoder, PoseEncoder, MESSAGE_ENCODING, MOUNTS_TOPIC, TRANSFORMS_TOPIC,
};
use lidarflow_node::{BoxError, Context, Sink};

use crate::foxglove::{viewer_encoders, Upstream};
use crate::Stage;

/// Buffer between the MCAP writer and the file: chunks are written whole, so this only
/// batches the small records between them.
const FILE_BUFFER_BYTES: usize = 1024 * 1024;

/// An MCAP channel: its id and its next sequence number.
struct Channel {
    id: u16,
    sequence: u32,
}

impl Channel {
    fn header(&mut self, stamp_ns: u64) -> MessageHeader {
        self.sequence = self.sequence.wrapping_add(1);
        MessageHeader {
            channel_id: self.id,
            sequence: self.sequence,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        }
    }
}

/// The recorder: the open writer, its channels, encoders and one reused buffer.
pub struct Mcap {
    writer: Option<::mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    temp: PathBuf,
    upstream: Upstream,
    clouds: PointCloudEncoder,
    boxes: BoxEncoder,
    poses: PoseEncoder,
    points_channel: Channel,
    boxes_channel: Option<Channel>,
    /// Transforms and trajectory channels, when a mapper is upstream.
    pose_channels: Option<(Channel, Channel)>,
    mounts: MountEncoder,
    /// The mounts' channel while they are still to be written (once, with the first
    /// frame), when sensors upstream are mounted.
    mounts_channel: Option<Channel>,
    encoded: Vec<u8>,
}

/// The temporary name `NAME.mcap` is written under: `.NAME.mcap.tmp`, same folder.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

impl Mcap {
    /// Creates the folder and the temporary file, writes the header, schemas and
    /// channels, subscribes upstream.
    pub fn new(stage: &Stage<'_>, params: &McapParams) -> anyhow::Result<Self> {
        let path = params.path.clone();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the folder of {}", path.display()))?;
        }
        let temp = temp_path(&path);
        if temp.exists() {
            let partial = path.with_extension("mcap.partial");
            if std::fs::rename(&temp, &partial).is_ok() {
                tracing::info!(
                    "[{}] an earlier recording of {} was cut short; kept as {} (`mcap recover` \
                     reads it)",
                    stage.node.name,
                    path.display(),
                    partial.display()
                );
            }
        }
        let file =
            File::create(&temp).with_context(|| format!("cannot create {}", temp.display()))?;
        let compression = match params.compression {
            McapCompression::Zstd => Some(::mcap::Compression::Zstd),
            McapCompression::Lz4 => Some(::mcap::Compression::Lz4),
            McapCompression::None => None,
        };
        let options = ::mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(params.chunk_size_bytes))
            .profile("")
            .library(concat!("lidarflow ", env!("CARGO_PKG_VERSION")));
        let mut writer = options
            .create(BufWriter::with_capacity(FILE_BUFFER_BYTES, file))
            .with_context(|| format!("cannot start {}", temp.display()))?;
        let upstream = Upstream::open(stage)?;
        let input = stage.input_name();
        let mut add = |kind: MessageKind, topic: &str| -> anyhow::Result<Channel> {
            let schema = kind.schema();
            let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
            let id = writer.add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new())?;
            Ok(Channel { id, sequence: 0 })
        };
        let points_channel = add(MessageKind::PointCloud, &points_topic(input))?;
        let boxes_channel = match &upstream.boxes {
            Some((name, _)) => Some(add(MessageKind::SceneUpdate, &boxes_topic(name))?),
            None => None,
        };
        let pose_channels = match &upstream.poses {
            Some((name, _)) => Some((
                add(MessageKind::FrameTransform, TRANSFORMS_TOPIC)?,
                add(MessageKind::PosesInFrame, &trajectory_topic(name))?,
            )),
            None => None,
        };
        let mounts_channel = match upstream.mounts.is_empty() {
            true => None,
            false => Some(add(MessageKind::FrameTransforms, MOUNTS_TOPIC)?),
        };
        let (clouds, boxes, poses, mounts) = viewer_encoders(&params.output, &upstream);
        Ok(Self {
            writer: Some(writer),
            path,
            temp,
            upstream,
            clouds,
            boxes,
            poses,
            points_channel,
            boxes_channel,
            pose_channels,
            mounts,
            mounts_channel,
            encoded: Vec::new(),
        })
    }

    fn write_frame(&mut self, frame: &Frame, stamp_ns: u64) -> anyhow::Result<()> {
        let Some(writer) = &mut self.writer else {
            anyhow::bail!("the recording was already closed");
        };
        let header = frame.header();
        if let Some(channel) = &mut self.mounts_channel {
            // Fixed for the whole recording: written once, before the first cloud (tried
            // again with the next frame if the write failed).
            self.mounts.encode(stamp_ns, &mut self.encoded);
            writer.write_to_known_channel(&channel.header(stamp_ns), &self.encoded)?;
            self.mounts_channel = None;
        }
        self.clouds
            .encode(header, frame.points(), &mut self.encoded);
        writer.write_to_known_channel(&self.points_channel.header(stamp_ns), &self.encoded)?;
        if let Some(channel) = &mut self.boxes_channel {
            let (encoder, encoded) = (&mut self.boxes, &mut self.encoded);
            let mut found = false;
            self.upstream.boxes_of(header.sequence, |boxes| {
                encoder.encode(stamp_ns, boxes, encoded);
                found = true;
            });
            if found {
                writer.write_to_known_channel(&channel.header(stamp_ns), &self.encoded)?;
            }
        }
        if let Some((transforms, trajectory)) = &mut self.pose_channels {
            let (encoder, encoded) = (&mut self.poses, &mut self.encoded);
            let mut result = Ok(());
            let mut last_ns = None;
            self.upstream.new_poses(|pose| {
                encoder.encode_transform(pose, encoded);
                if result.is_ok() {
                    result =
                        writer.write_to_known_channel(&transforms.header(pose.stamp_ns), encoded);
                }
                last_ns = Some(pose.stamp_ns);
            });
            result?;
            if let Some(pose_ns) = last_ns {
                self.poses.encode_trajectory(&mut self.encoded);
                writer.write_to_known_channel(&trajectory.header(pose_ns), &self.encoded)?;
            }
        }
        Ok(())
    }
}

impl Sink for Mcap {
    /// Writes the frame's points, its boxes, and the poses that arrived since the last
    /// frame.
    fn consume(&mut self, _ctx: &mut Context, frame: &Frame) -> Result<(), BoxError> {
        let stamp_ns = frame.header().last_point_ns;
        self.write_frame(frame, stamp_ns)
            .map_err(|e| format!("cannot write {}: {e}", self.temp.display()).into())
    }

    /// Writes the summary and gives the file its final name, once, when the node stops
    /// (whatever stopped it).
    fn finish(&mut self, ctx: &mut Context) {
        let Some(mut writer) = self.writer.take() else {
            return;
        };
        let finished = writer
            .finish()
            .map_err(anyhow::Error::from)
            .and_then(|_| {
                let mut file = writer.into_inner();
                std::io::Write::flush(&mut file)?;
                file.get_ref().sync_all()?;
                Ok(())
            })
            .and_then(|()| Ok(std::fs::rename(&self.temp, &self.path)?));
        match finished {
            Ok(()) => tracing::info!("[{}] wrote {}", ctx.spec.name(), self.path.display()),
            Err(e) => tracing::error!(
                "[{}] cannot finish {}: {e} (the partial recording is {})",
                ctx.spec.name(),
                self.path.display(),
                self.temp.display()
            ),
        }
    }
}

/// Runs a `mcap` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<McapParams>()?;
    let mcap = Mcap::new(stage, params)?;
    Ok(lidarflow_node::run_sink(stage.as_mut(), mcap)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_temporary_name_is_hidden_beside_the_file() {
        assert_eq!(
            temp_path(Path::new("out/drive.mcap")),
            Path::new("out/.drive.mcap.tmp")
        );
    }
}
