//! ROS 2 bags (rosbag2 .db3 and .mcap): a topic's messages in time order.
//!
//! [`TopicReader::open`] takes a bag's storage file (`drive_0.db3`, `drive_0.mcap`) or
//! its folder (the one storage file in it) and a topic, and hands out that topic's
//! messages one by one with their receive times, as rosbag2 stored them: the CDR bytes,
//! encapsulation header included. A `.db3` is read with SQLite the way
//! rosbag2_storage_sqlite3 lays it out (the `topics` and `messages` tables, schema 1 to
//! 4; `ORDER BY timestamp, id`, in batches, so a bag of any size streams); an `.mcap`
//! with the `mcap` crate's streaming reader (zstd and lz4 chunks), `log_time` as the
//! time. Split bags (several storage files) and per-message compression are refused
//! with a message that says so.
//!
//! Each storage is a cargo feature, both on by default: `db3` (SQLite, its C source
//! compiled in, about 40 s of a clean build) and `mcap`. A lean robot build without
//! them still compiles every caller; opening a bag then is [`BagError::NotBuilt`].

#[cfg(feature = "mcap")]
use std::collections::BTreeMap;
#[cfg(feature = "db3")]
use std::collections::VecDeque;
#[cfg(feature = "mcap")]
use std::fs::File;
#[cfg(feature = "mcap")]
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// The storage formats this build reads (file extensions), by its cargo features.
pub const FORMATS: &[&str] = &[
    #[cfg(feature = "db3")]
    "db3",
    #[cfg(feature = "mcap")]
    "mcap",
];

/// Message keys fetched from SQLite per query (each message's data is then read alone,
/// so a batch of large clouds is never held at once).
#[cfg(feature = "db3")]
const BATCH: i64 = 256;

/// Why a bag cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file or folder cannot be opened.
    #[error("cannot open {0}: {1}")]
    Open(PathBuf, std::io::Error),
    /// Neither a `.db3` nor an `.mcap`, nor a folder with exactly one of them.
    #[error("{0}: {1}")]
    NotABag(PathBuf, String),
    /// SQLite refused the file or a query (not a rosbag2 database, or damaged).
    #[cfg(feature = "db3")]
    #[error("{0}: not a readable rosbag2 .db3 ({1})")]
    Sqlite(PathBuf, rusqlite::Error),
    /// The MCAP stream is damaged or truncated.
    #[cfg(feature = "mcap")]
    #[error("{0}: {1} (after {2} messages of the topic)")]
    Mcap(PathBuf, mcap::McapError, u64),
    /// A storage format this build leaves out (its cargo feature is off).
    #[error(
        "{0}: this lidarflow was built without ROS 2 bag support for .{1} files; \
         rebuild it with the default features (or `--features rosbag`)"
    )]
    NotBuilt(PathBuf, &'static str),
    /// The bag has no such topic.
    #[error("{path}: no topic `{topic}`; the bag has {}", list(.topics))]
    NoTopic {
        /// The bag.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The topics there are (name, type).
        topics: Vec<(String, String)>,
    },
}

fn list(topics: &[(String, String)]) -> String {
    if topics.is_empty() {
        return "no topics".to_string();
    }
    let all: Vec<String> = topics.iter().map(|(n, t)| format!("{n} ({t})")).collect();
    all.join(", ")
}

/// One message of a topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// When the recorder received it, ns since the Unix epoch.
    pub time_ns: u64,
    /// The serialized message (CDR, with its encapsulation header).
    pub data: Vec<u8>,
}

enum Storage {
    /// A build without any storage format: never made (opening is `NotBuilt`).
    #[cfg(not(any(feature = "db3", feature = "mcap")))]
    #[allow(dead_code)]
    None(std::convert::Infallible),
    #[cfg(feature = "db3")]
    Sqlite {
        db: rusqlite::Connection,
        topic_id: i64,
        /// The last (timestamp, id) handed out: the next batch starts after it.
        after: (i64, i64),
        /// The next messages' (timestamp, id).
        batch: VecDeque<(i64, i64)>,
        done: bool,
    },
    #[cfg(feature = "mcap")]
    Mcap {
        reader: Box<mcap::io::MessageReader<BufReader<File>>>,
        /// The topics seen so far (name, schema name), for the error when the one
        /// asked for never came.
        seen: BTreeMap<String, String>,
        delivered: u64,
    },
}

/// A topic of a bag, read message by message.
pub struct TopicReader {
    path: PathBuf,
    topic: String,
    /// The topic's message type, once known (at once for a `.db3`, with the first
    /// message for an `.mcap`).
    type_name: Option<String>,
    storage: Storage,
}

/// The one storage file of a bag given as a file or a folder; [`BagError::NotBuilt`]
/// for a format this build leaves out.
pub fn storage_file(path: &Path) -> Result<PathBuf, BagError> {
    let file = find_storage_file(path)?;
    for format in ["db3", "mcap"] {
        if extension(&file) == Some(format) && !FORMATS.contains(&format) {
            return Err(BagError::NotBuilt(file, format));
        }
    }
    Ok(file)
}

fn find_storage_file(path: &Path) -> Result<PathBuf, BagError> {
    let meta = std::fs::metadata(path).map_err(|e| BagError::Open(path.to_path_buf(), e))?;
    if !meta.is_dir() {
        return Ok(path.to_path_buf());
    }
    let entries = std::fs::read_dir(path).map_err(|e| BagError::Open(path.to_path_buf(), e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(extension(p), Some("db3" | "mcap")))
        .collect();
    files.sort();
    match files.len() {
        1 => Ok(files.remove(0)),
        0 => Err(BagError::NotABag(
            path.to_path_buf(),
            "no .db3 or .mcap file in the folder".to_string(),
        )),
        n => Err(BagError::NotABag(
            path.to_path_buf(),
            format!(
                "{n} storage files (a split bag): give one file, or merge them with \
                 `ros2 bag convert`"
            ),
        )),
    }
}

fn extension(path: &Path) -> Option<&str> {
    path.extension().and_then(|e| e.to_str())
}

impl TopicReader {
    /// Opens `topic` of the bag at `path` (a storage file or a bag folder).
    // Without `mcap`, every arm returns early: the reader below is never built.
    #[cfg_attr(not(feature = "mcap"), allow(unreachable_code, unused_variables))]
    pub fn open(path: &Path, topic: &str) -> Result<Self, BagError> {
        let path = storage_file(path)?;
        let storage = match extension(&path) {
            #[cfg(feature = "db3")]
            Some("db3") => return Self::open_sqlite(path, topic),
            #[cfg(not(feature = "db3"))]
            Some("db3") => return Err(BagError::NotBuilt(path, "db3")),
            #[cfg(not(feature = "mcap"))]
            Some("mcap") => return Err(BagError::NotBuilt(path, "mcap")),
            #[cfg(feature = "mcap")]
            Some("mcap") => {
                let file = File::open(&path).map_err(|e| BagError::Open(path.clone(), e))?;
                Storage::Mcap {
                    reader: Box::new(mcap::io::MessageReader::new(BufReader::new(file))),
                    seen: BTreeMap::new(),
                    delivered: 0,
                }
            }
            Some("zstd") => {
                return Err(BagError::NotABag(
                    path,
                    "a compressed bag (compression_mode: file): decompress it first \
                     (`zstd -d`)"
                        .to_string(),
                ))
            }
            _ => {
                return Err(BagError::NotABag(
                    path,
                    "not a rosbag2 storage file (.db3 or .mcap)".to_string(),
                ))
            }
        };
        Ok(Self {
            path,
            topic: topic.to_string(),
            type_name: None,
            storage,
        })
    }

    #[cfg(feature = "db3")]
    fn open_sqlite(path: PathBuf, topic: &str) -> Result<Self, BagError> {
        let sql = |e| BagError::Sqlite(path.clone(), e);
        let flags = rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY;
        let db = rusqlite::Connection::open_with_flags(&path, flags).map_err(sql)?;
        let topics: Vec<(i64, String, String)> = {
            let mut q = db
                .prepare("SELECT id, name, type FROM topics ORDER BY id")
                .map_err(sql)?;
            let rows = q
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
                .map_err(sql)?;
            rows.collect::<Result<_, _>>().map_err(sql)?
        };
        let Some((topic_id, _, type_name)) = topics.iter().find(|t| t.1 == topic).cloned() else {
            return Err(BagError::NoTopic {
                path,
                topic: topic.to_string(),
                topics: topics.into_iter().map(|(_, n, t)| (n, t)).collect(),
            });
        };
        Ok(Self {
            path,
            topic: topic.to_string(),
            type_name: Some(type_name),
            storage: Storage::Sqlite {
                db,
                topic_id,
                after: (i64::MIN, i64::MIN),
                batch: VecDeque::new(),
                done: false,
            },
        })
    }

    /// The bag's storage file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The topic read.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The topic's message type (`velodyne_msgs/msg/VelodyneScan`), once known: at once
    /// for a `.db3`, after the first [`next_message`](Self::next_message) for an `.mcap`.
    pub fn type_name(&self) -> Option<&str> {
        self.type_name.as_deref()
    }

    /// The next message of the topic; `None` at the end of the bag. An `.mcap` that
    /// ends without one message of the topic is [`BagError::NoTopic`].
    pub fn next_message(&mut self) -> Result<Option<BagMessage>, BagError> {
        match &mut self.storage {
            #[cfg(not(any(feature = "db3", feature = "mcap")))]
            Storage::None(never) => match *never {},
            #[cfg(feature = "db3")]
            Storage::Sqlite {
                db,
                topic_id,
                after,
                batch,
                done,
            } => {
                let sql = |e| BagError::Sqlite(self.path.clone(), e);
                if batch.is_empty() && !*done {
                    // Keyset pagination on rosbag2's `timestamp_idx`: the range starts at
                    // the last timestamp, ties broken by id.
                    let mut q = db
                        .prepare_cached(
                            "SELECT timestamp, id FROM messages WHERE topic_id = ?1 \
                             AND timestamp >= ?2 AND (timestamp > ?2 OR id > ?3) \
                             ORDER BY timestamp, id LIMIT ?4",
                        )
                        .map_err(sql)?;
                    let rows = q
                        .query_map((*topic_id, after.0, after.1, BATCH), |r| {
                            Ok((r.get(0)?, r.get(1)?))
                        })
                        .map_err(sql)?;
                    for row in rows {
                        batch.push_back(row.map_err(sql)?);
                    }
                    *done = (batch.len() as i64) < BATCH;
                }
                let Some((time, id)) = batch.pop_front() else {
                    return Ok(None);
                };
                *after = (time, id);
                let data: Vec<u8> = db
                    .prepare_cached("SELECT data FROM messages WHERE id = ?1")
                    .and_then(|mut q| q.query_row([id], |r| r.get(0)))
                    .map_err(sql)?;
                Ok(Some(BagMessage {
                    time_ns: u64::try_from(time).unwrap_or(0),
                    data,
                }))
            }
            #[cfg(feature = "mcap")]
            Storage::Mcap {
                reader,
                seen,
                delivered,
            } => {
                for message in reader.by_ref() {
                    let message =
                        message.map_err(|e| BagError::Mcap(self.path.clone(), e, *delivered))?;
                    let channel = &message.channel;
                    let schema = channel.schema.as_ref().map_or("", |s| s.name.as_str());
                    if channel.topic != self.topic {
                        if !seen.contains_key(&channel.topic) {
                            seen.insert(channel.topic.clone(), schema.to_string());
                        }
                        continue;
                    }
                    if self.type_name.is_none() {
                        self.type_name = Some(schema.to_string());
                    }
                    *delivered += 1;
                    return Ok(Some(BagMessage {
                        time_ns: message.log_time,
                        data: message.data.into_owned(),
                    }));
                }
                if *delivered == 0 {
                    return Err(BagError::NoTopic {
                        path: self.path.clone(),
                        topic: self.topic.clone(),
                        topics: std::mem::take(seen).into_iter().collect(),
                    });
                }
                Ok(None)
            }
        }
    }
}
