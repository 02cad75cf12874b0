//! rmw_zenoh's conventions (ROS 2 Humble, Jazzy, Kilted and Rolling; rmw_zenoh_cpp 0.1.2,
//! 0.2.4, 0.6 and later): the key expression a topic's messages are put on, the
//! liveliness tokens that make a node and its publishers visible to `ros2 topic list` /
//! `ros2 node list`, and the attachment every message carries. Taken from rmw_zenoh's
//! `docs/design.md`, `liveliness_utils.cpp`, `attachment_helpers.cpp` and `qos.cpp`.
//!
//! The distributions differ in one place ([`Distro`]): Humble's rosidl has no type
//! hashes, so its rmw_zenoh writes `TypeHashNotSupported` where the others write the
//! RIHS01 hash (ros2/rmw_zenoh#388, "Updates to compile against Humble"); a subscriber
//! of one distribution therefore never matches a publisher of the other. The attachment
//! is the same 33 bytes everywhere (Humble's `RMW_GID_STORAGE_SIZE` is 24, but its
//! rmw_zenoh hard-codes a 16-byte GID), and the GID is the XXH3-128 of the token.

use std::fmt::Write as _;

/// A message type as rmw_zenoh names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageType {
    /// The ROS 2 name (`sensor_msgs/msg/PointCloud2`).
    pub name: &'static str,
    /// The name in key expressions and tokens (`sensor_msgs::msg::dds_::PointCloud2_`,
    /// the DDS-mangled name rmw_zenoh keeps).
    pub dds_name: &'static str,
    /// The type's REP-2011 hash (`RIHS01_` and the SHA-256 of its type description), as
    /// ROS 2 Jazzy's rosidl computes it; a subscriber only matches the same hash.
    pub hash: &'static str,
}

/// `sensor_msgs/msg/PointCloud2` (hash of the Jazzy / Kilted definition; recomputed
/// from the ROS message definitions in `tests/type_hash.rs`, and checked in
/// `crates/lidarflow/tests/ros2.rs` against rosbags' `hash_rihs01`).
pub const POINT_CLOUD2: MessageType = MessageType {
    name: "sensor_msgs/msg/PointCloud2",
    dds_name: "sensor_msgs::msg::dds_::PointCloud2_",
    hash: "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
};

/// `geometry_msgs/msg/PoseStamped` (hash as for [`POINT_CLOUD2`]).
pub const POSE_STAMPED: MessageType = MessageType {
    name: "geometry_msgs/msg/PoseStamped",
    dds_name: "geometry_msgs::msg::dds_::PoseStamped_",
    hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};

/// `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`; hash as for [`POINT_CLOUD2`]).
pub const TF_MESSAGE: MessageType = MessageType {
    name: "tf2_msgs/msg/TFMessage",
    dds_name: "tf2_msgs::msg::dds_::TFMessage_",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};

/// The ROS 2 distribution whose rmw_zenoh a publisher speaks to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Distro {
    /// Humble Hawksbill (rmw_zenoh 0.1): no type hashes.
    Humble,
    /// Jazzy Jalisco (rmw_zenoh 0.2).
    #[default]
    Jazzy,
    /// Kilted Kaiju (rmw_zenoh 0.6): Jazzy's conventions and type hashes (the message
    /// definitions lidarflow publishes did not change).
    Kilted,
}

/// What Humble's rmw_zenoh writes in place of a type hash.
pub const HUMBLE_TYPE_HASH: &str = "TypeHashNotSupported";

impl Distro {
    /// Every distribution's name, as the `distro` parameter spells it.
    pub const NAMES: [&'static str; 3] = ["humble", "jazzy", "kilted"];

    /// The distribution called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "humble" => Some(Self::Humble),
            "jazzy" => Some(Self::Jazzy),
            "kilted" => Some(Self::Kilted),
            _ => None,
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Humble => "humble",
            Self::Jazzy => "jazzy",
            Self::Kilted => "kilted",
        }
    }

    /// `ty` as this distribution's rmw_zenoh names it in keys and tokens.
    pub fn message_type(self, ty: MessageType) -> MessageType {
        match self {
            Self::Humble => MessageType {
                hash: HUMBLE_TYPE_HASH,
                ..ty
            },
            Self::Jazzy | Self::Kilted => ty,
        }
    }
}

/// The liveliness tokens' admin space.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// The key expression of a topic's messages: `<domain_id>/<topic>/<type>/<hash>`, the
/// topic without its leading and trailing `/` (inner ones stay).
pub fn topic_key_expr(domain_id: u32, topic: &str, ty: &MessageType) -> String {
    let topic = topic.strip_prefix('/').unwrap_or(topic);
    let topic = topic.strip_suffix('/').unwrap_or(topic);
    format!("{domain_id}/{topic}/{}/{}", ty.dds_name, ty.hash)
}

/// A name inside a liveliness token: every `/` becomes `%` (an empty name is `%`).
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".to_string()
    } else {
        name.replace('/', "%")
    }
}

/// Where an entity lives: what every one of its tokens starts with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    /// The ROS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u32,
    /// The Zenoh session's id, as zenoh prints it (lowercase hex).
    pub zid: String,
    /// The node's id within the session (rmw_zenoh counts entities from 0).
    pub node_id: u32,
    /// The node's namespace (`/` for none).
    pub namespace: String,
    /// The node's name.
    pub name: String,
}

impl NodeIdentity {
    /// The node's token: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<name>`
    /// (the enclave `%`: none).
    pub fn node_token(&self) -> String {
        self.token(self.node_id, "NN")
    }

    /// A publisher's token: the node's chunks with entity `MP`, then the topic, type,
    /// hash and QoS.
    pub fn publisher_token(
        &self,
        entity_id: u32,
        topic: &str,
        ty: &MessageType,
        qos: &Qos,
    ) -> String {
        self.topic_token(entity_id, "MP", topic, ty, qos)
    }

    /// A subscription's token: as a publisher's, with entity `MS`.
    pub fn subscription_token(
        &self,
        entity_id: u32,
        topic: &str,
        ty: &MessageType,
        qos: &Qos,
    ) -> String {
        self.topic_token(entity_id, "MS", topic, ty, qos)
    }

    fn topic_token(
        &self,
        entity_id: u32,
        entity: &str,
        topic: &str,
        ty: &MessageType,
        qos: &Qos,
    ) -> String {
        let mut token = self.token(entity_id, entity);
        let _ = write!(
            token,
            "/{}/{}/{}/{}",
            mangle(topic),
            ty.dds_name,
            ty.hash,
            qos.key()
        );
        token
    }

    fn token(&self, entity_id: u32, entity: &str) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{entity}/%/{}/{}",
            self.domain_id,
            self.zid,
            self.node_id,
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }
}

/// A publisher's reliability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Retried until delivered (rmw_zenoh's default).
    Reliable,
    /// May be dropped.
    BestEffort,
}

/// Whether a publisher keeps its last messages for subscribers that join later.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Only subscribers present when a message is sent get it (rmw_zenoh's default).
    Volatile,
    /// The last `depth` messages are kept and handed to late subscribers (tf2's
    /// `/tf_static`): rmw_zenoh keeps them in a zenoh-ext advanced publisher's cache.
    TransientLocal,
}

/// The QoS a token advertises: keep-last, no deadline, lifespan or lease.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliable or best effort.
    pub reliability: Reliability,
    /// Volatile or transient local.
    pub durability: Durability,
    /// The keep-last history depth.
    pub depth: u32,
}

/// rmw_zenoh's default history depth (`qos.cpp`); a token leaves it out.
const DEFAULT_DEPTH: u32 = 42;

impl Qos {
    /// The token's QoS chunk:
    /// `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>`,
    /// each part empty where it equals rmw_zenoh's default (reliable, volatile, keep
    /// last, depth 42, infinite durations, automatic liveliness); `rmw/types.h` numbers
    /// best effort 2 and transient local 1. A reliable depth-7 publisher: `::,7:,:,:,,`;
    /// tf2's static broadcaster (reliable, transient local, depth 1): `:1:,1:,:,:,,`.
    pub fn key(&self) -> String {
        let reliability = match self.reliability {
            Reliability::Reliable => "",
            Reliability::BestEffort => "2",
        };
        let durability = match self.durability {
            Durability::Volatile => "",
            Durability::TransientLocal => "1",
        };
        let depth = if self.depth == DEFAULT_DEPTH {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }
}

/// Bytes of an attachment: two i64, the GID's length byte, the 16-byte GID.
pub const ATTACHMENT_BYTES: usize = 33;

/// The attachment rmw_zenoh puts on every message (`attachment_helpers.cpp`, zenoh-ext
/// serialization: integers little-endian, the `std::array` GID as a sequence with a
/// LEB128 length). rmw_zenoh drops a sample that has none.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's message count, from 1.
    pub sequence_number: i64,
    /// When the message was published, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's 16-byte id.
    pub source_gid: [u8; 16],
}

/// Why bytes are not an rmw_zenoh attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("not an rmw_zenoh attachment: {len} bytes, expected {ATTACHMENT_BYTES} with a GID of 16")]
pub struct AttachmentError {
    /// The length found.
    pub len: usize,
}

impl Attachment {
    /// The attachment's bytes.
    pub fn encode(&self) -> [u8; ATTACHMENT_BYTES] {
        let mut out = [0u8; ATTACHMENT_BYTES];
        out[0..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.source_gid);
        out
    }

    /// Reads an attachment.
    pub fn decode(bytes: &[u8]) -> Result<Self, AttachmentError> {
        let fail = AttachmentError { len: bytes.len() };
        if bytes.len() != ATTACHMENT_BYTES || bytes[16] != 16 {
            return Err(fail);
        }
        let i64_at = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[i..i + 8]);
            i64::from_le_bytes(b)
        };
        let mut source_gid = [0u8; 16];
        source_gid.copy_from_slice(&bytes[17..]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp_ns: i64_at(8),
            source_gid,
        })
    }
}

/// An entity's GID as rmw_zenoh computes it (`liveliness_utils.cpp`, `Entity::Entity`):
/// the XXH3-128 hash of its liveliness token, its low 64 bits then its high 64 bits,
/// each little-endian. So the GID of a message's attachment is the one `ros2 topic info
/// -v` lists for its publisher.
pub fn gid_of(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const STRING: MessageType = MessageType {
        name: "std_msgs/msg/String",
        dds_name: "std_msgs::msg::dds_::String_",
        hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    };

    #[test]
    fn the_design_documents_examples_come_out_verbatim() {
        // rmw_zenoh docs/design.md: the talker's topic and tokens.
        assert_eq!(
            topic_key_expr(0, "/chatter", &STRING),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let talker = NodeIdentity {
            domain_id: 0,
            zid: "8b20917502ee955ac4476e0266340d5c".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "talker".into(),
        };
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            depth: 7,
        };
        assert_eq!(
            talker.publisher_token(10, "/chatter", &STRING, &qos),
            "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        let listener = NodeIdentity {
            zid: "aac3178e146ba6f1fc6e6a4085e77f21".into(),
            name: "listener".into(),
            ..talker
        };
        assert_eq!(
            listener.node_token(),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
        );
    }

    #[test]
    fn namespaces_and_nested_topics_are_mangled() {
        assert_eq!(
            topic_key_expr(3, "/robot1/points/", &POINT_CLOUD2),
            format!(
                "3/robot1/points/sensor_msgs::msg::dds_::PointCloud2_/{}",
                POINT_CLOUD2.hash
            )
        );
        assert_eq!(mangle("/robot1/points"), "%robot1%points");
        assert_eq!(mangle(""), "%");
        let qos = Qos {
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
            depth: 42,
        };
        assert_eq!(qos.key(), "2::,:,:,:,,");
    }

    #[test]
    fn a_static_transform_publishers_token_comes_out_as_ros_writes_it() {
        // Captured from ROS 2's `static_transform_publisher` on rmw_zenoh (domain 87).
        let node = NodeIdentity {
            domain_id: 87,
            zid: "35014fbe89d585c32f08f47d73e62323".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "static_transform_publisher_QjRTOJWJVsBx8onc".into(),
        };
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::TransientLocal,
            depth: 1,
        };
        assert_eq!(
            node.publisher_token(11, "/tf_static", &TF_MESSAGE, &qos),
            "@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/static_transform_publisher_QjRTOJWJVsBx8onc/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/:1:,1:,:,:,,"
        );
    }

    #[test]
    fn the_attachment_is_33_bytes_and_round_trips() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp_ns: 1_700_000_000_000_000_000,
            source_gid: gid_of("token"),
        };
        let bytes = a.encode();
        assert_eq!(&bytes[0..8], &[1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(bytes[16], 16);
        assert_eq!(Attachment::decode(&bytes), Ok(a));
        assert!(Attachment::decode(&bytes[..32]).is_err());
        let mut bad = bytes;
        bad[16] = 15;
        assert!(Attachment::decode(&bad).is_err());
    }

    #[test]
    fn humble_names_types_without_a_hash() {
        // As a Humble rmw_zenoh puts /clock (a log of one, carla-simulator/carla#9735).
        let clock = MessageType {
            name: "rosgraph_msgs/msg/Clock",
            dds_name: "rosgraph_msgs::msg::dds_::Clock_",
            hash: "RIHS01_",
        };
        assert_eq!(
            topic_key_expr(0, "/clock", &Distro::Humble.message_type(clock)),
            "0/clock/rosgraph_msgs::msg::dds_::Clock_/TypeHashNotSupported"
        );
        for distro in [Distro::Jazzy, Distro::Kilted] {
            assert_eq!(distro.message_type(POINT_CLOUD2), POINT_CLOUD2);
        }
        for name in Distro::NAMES {
            assert_eq!(Distro::from_name(name).unwrap().name(), name);
        }
    }

    #[test]
    fn gids_are_xxh3_128_low_half_first() {
        assert_ne!(gid_of("@ros2_lv/0/a/0/1/MP"), gid_of("@ros2_lv/0/a/0/2/MP"));
        // xxHash's published value for the empty input (seed 0, default secret):
        // 0x99aa06d3014798d86001c324468d497f; low64 0x6001c324468d497f comes first.
        let gid = gid_of("");
        assert_eq!(gid[..8], 0x6001_c324_468d_497f_u64.to_le_bytes());
        assert_eq!(gid[8..], 0x99aa_06d3_0147_98d8_u64.to_le_bytes());
    }
}
