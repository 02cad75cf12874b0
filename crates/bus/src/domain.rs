//! Where a graph's iceoryx2 state lives: a private folder and a shared-memory prefix
//! of its own.
//!
//! iceoryx2 keeps its bookkeeping (node and service files, event sockets) under one
//! root folder, `/tmp/iceoryx2/` by default, shared by every program of every user on
//! the machine, and its shared memory in `/dev/shm` under the prefix `iox2_`. lidarflow
//! gives each graph its own instead:
//!
//! - a tag `lf<hash>`, where the hash is FNV-1a (32 bits, 8 hex digits) of the user id
//!   and the graph name;
//! - the root `<runtime dir>/<tag>/`, a folder only its owner can enter (0700; checked
//!   to be this user's, not merely created), so no other user reaches even the files
//!   iceoryx2 makes world-readable; a file `graph` in it names the graph;
//! - the prefix `<tag>.` for its files. POSIX shared memory names are flat, so the
//!   `/dev/shm` files cannot sit in that folder; iceoryx2 creates the data segments
//!   0600 and its global management segment (a node counter) 0666, which
//!   [`Domain::tighten`] narrows to 0600.
//!
//! The tag is a hash rather than the graph's name because iceoryx2's event sockets are
//! named root + prefix + a decimal u128 id + `.event`, and a Unix socket path holds 107
//! bytes: with the name (up to 32 characters) in both the folder and the prefix, a graph
//! under `/run/user/1000/lidarflow` would not fit. [`Domain::of`] refuses a runtime dir
//! too long even for the tag.
//!
//! So two graphs (or two users) never share a file, a launcher can remove everything
//! its graph left behind (a half-created service file of a node killed mid-start, a
//! huge data segment whose creation failed) without touching anything else, and
//! "nothing left behind" is checkable exactly: [`Domain::files`].

use std::path::{Path, PathBuf};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::{
    CallbackProgression, Config, FileName, NodeState, Path as IoxPath, SemanticString,
};

use crate::{OpenError, Service};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The longest path a Unix socket may have (`sun_path` is 108 bytes with its NUL).
const MAX_SOCKET_PATH: usize = 107;

/// What iceoryx2 appends to root + prefix for an event socket: a u128 id in decimal
/// (at most 39 digits) and `.event`.
const EVENT_SOCKET_TAIL: usize = 39 + ".event".len();

/// The lock file a launcher holds for as long as it runs its graph.
const LAUNCHER_LOCK: &str = "launcher.lock";

/// The file in a graph's folder that holds the graph's name.
const GRAPH_NAME: &str = "graph";

/// A service file iceoryx2 has not finished writing has this mode (it is 0400 once
/// complete); older than [`HALF_CREATED_AGE`], its creator died while writing it.
const HALF_CREATED_MODE: u32 = 0o600;

/// How old a data segment no process maps must be before it counts as leaked.
const UNMAPPED_SEGMENT_AGE: std::time::Duration = std::time::Duration::from_secs(2);

/// The files iceoryx2 writes once and then makes read-only (its static storage).
const STATIC_SUFFIXES: [&str; 5] = [
    ".service",
    ".details",
    ".service_tag",
    ".port_tag",
    ".node_monitor_context",
];

/// How old a half-written service file must be to count as abandoned: iceoryx2 writes
/// one in microseconds and gives up opening a busy one after its 1 s creation timeout.
const HALF_CREATED_AGE: std::time::Duration = std::time::Duration::from_secs(1);

/// Where lidarflow keeps per-user state (launchers' status files, graphs' folders):
/// `$LIDARFLOW_RUNTIME_DIR`, else `$XDG_RUNTIME_DIR/lidarflow`, else
/// `/tmp/lidarflow-<uid>`.
pub fn runtime_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("LIDARFLOW_RUNTIME_DIR") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR") {
        return PathBuf::from(dir).join("lidarflow");
    }
    PathBuf::from(format!("/tmp/lidarflow-{}", uid()))
}

/// This process's user id (the owner of `/proc/self`).
fn uid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(0, |m| m.uid())
}

/// Creates `dir` (and its parents) readable by its owner only, and refuses a folder
/// that exists but belongs to another user or lets others in.
pub fn create_private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)?;
    let meta = std::fs::metadata(dir)?;
    if meta.uid() != uid() {
        return Err(std::io::Error::other(format!(
            "{} belongs to user {}, not to this user ({})",
            dir.display(),
            meta.uid(),
            uid()
        )));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
    }
    Ok(())
}

/// The graphs that have a folder in the runtime dir (running or not), sorted.
pub fn graphs() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(runtime_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read_to_string(e.path().join(GRAPH_NAME)).ok())
        .map(|name| name.trim().to_string())
        .collect();
    names.sort();
    names.dedup();
    names
}

/// One graph's iceoryx2 state: its folder, root and shared-memory prefix.
#[derive(Debug, Clone)]
pub struct Domain {
    graph: String,
    dir: PathBuf,
    config: Config,
}

impl Domain {
    /// The domain of graph `graph`, its folder created (0700) if missing.
    pub fn of(graph: &str) -> Result<Self, OpenError> {
        let prefix = Self::prefix_of(graph);
        let dir = runtime_dir().join(prefix.trim_end_matches('.'));
        let fail = |reason: String| OpenError::Domain {
            dir: dir.clone(),
            reason,
        };
        create_private_dir(&dir).map_err(|e| fail(e.to_string()))?;
        let name_file = dir.join(GRAPH_NAME);
        if !name_file.exists() {
            std::fs::write(&name_file, graph).map_err(|e| fail(e.to_string()))?;
        }
        let mut root_text = dir.to_string_lossy().into_owned();
        root_text.push('/');
        let longest = root_text.len() + prefix.len() + EVENT_SOCKET_TAIL;
        if longest > MAX_SOCKET_PATH {
            return Err(fail(format!(
                "iceoryx2's sockets there would have paths of up to {longest} bytes, and a \
                 socket path holds {MAX_SOCKET_PATH}: point LIDARFLOW_RUNTIME_DIR at a \
                 shorter folder"
            )));
        }
        let root_path = IoxPath::new(root_text.as_bytes())
            .map_err(|e| fail(format!("not usable as iceoryx2's root: {e:?}")))?;
        let prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| fail(format!("shared-memory prefix {prefix:?}: {e:?}")))?;
        let mut config = Config::global_config().clone();
        config.global.set_root_path(&root_path);
        config.global.prefix = prefix;
        Ok(Self {
            graph: graph.to_string(),
            dir,
            config,
        })
    }

    /// The prefix of graph `graph`'s files, `<tag>.`: `lf` + FNV-1a of "uid/graph" in
    /// hex + `.`; the tag also names the graph's folder.
    pub fn prefix_of(graph: &str) -> String {
        let mut hash: u32 = 0x811c_9dc5;
        for byte in format!("{}/{graph}", uid()).bytes() {
            hash ^= u32::from(byte);
            hash = hash.wrapping_mul(0x0100_0193);
        }
        format!("lf{hash:08x}.")
    }

    /// The graph's name.
    pub fn graph(&self) -> &str {
        &self.graph
    }

    /// The graph's private folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The iceoryx2 configuration every node of the graph is created with.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The path of the file the graph's launcher holds locked while it runs.
    pub fn launcher_lock(&self) -> PathBuf {
        self.dir.join(LAUNCHER_LOCK)
    }

    /// This graph's files in `/dev/shm` (its prefix's).
    fn shm_files(&self) -> Vec<PathBuf> {
        let prefix = Self::prefix_of(&self.graph);
        std::fs::read_dir(SHM_DIR)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    }

    /// Every file iceoryx2 keeps for this graph: in its folder (the launcher's lock
    /// aside), and in `/dev/shm` under its prefix. Empty once a graph has stopped cleanly.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut files = Vec::new();
        walk(&self.dir, &mut files);
        files.retain(|f| !f.ends_with(LAUNCHER_LOCK) && !f.ends_with(GRAPH_NAME));
        files.extend(self.shm_files());
        files.sort();
        files
    }

    /// Removes every file of [`Self::files`]; only for a graph none of whose nodes is
    /// alive ([`Self::live_nodes`] is empty): what is left then is debris (a node
    /// killed while creating a service, a data segment whose creation failed).
    /// Returns how many files went.
    pub fn remove_all(&self) -> usize {
        let mut removed = 0;
        for file in self.files() {
            if std::fs::remove_file(&file).is_ok() {
                removed += 1;
            }
        }
        removed
    }

    /// Removes the graph's folder itself (its lock and name files, iceoryx2's empty
    /// folders), after [`Self::remove_all`]: a graph that stopped cleanly leaves nothing.
    pub fn remove_folder(&self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }

    /// Narrows iceoryx2's global management segment of this graph (a node counter it
    /// creates 0666 for every user) to its owner. Harmless to repeat.
    pub fn tighten(&self) {
        use std::os::unix::fs::PermissionsExt;
        for file in self.shm_files() {
            if file.to_string_lossy().ends_with(".global_mgmt") {
                let _ = std::fs::set_permissions(file, std::fs::Permissions::from_mode(0o600));
            }
        }
    }

    /// Removes this graph's publisher data segments (`/dev/shm/<tag>.*.data`) that no
    /// process maps: a node whose topic creation failed half way (a data segment too
    /// large for `/dev/shm`) leaves its file behind on every restart, and nothing else
    /// ever frees it. A live publisher maps its own within microseconds of creating it,
    /// so only segments older than `UNMAPPED_SEGMENT_AGE` go (one being created by a
    /// restarting node right now stays). Returns how many went.
    pub fn remove_unmapped_data_segments(&self) -> usize {
        let segments: Vec<PathBuf> = self
            .shm_files()
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".data"))
            .filter(|p| {
                std::fs::metadata(p)
                    .and_then(|m| m.modified())
                    .is_ok_and(|t| t.elapsed().is_ok_and(|age| age >= UNMAPPED_SEGMENT_AGE))
            })
            .collect();
        if segments.is_empty() {
            return 0;
        }
        let mapped = mapped_shm_files(&Self::prefix_of(&self.graph));
        let mut removed = 0;
        for segment in segments {
            if !mapped.contains(&segment) && std::fs::remove_file(&segment).is_ok() {
                removed += 1;
            }
        }
        removed
    }

    /// Removes the service files that a process died while writing (left 0600 for
    /// longer than any creation takes): iceoryx2 would otherwise refuse every later
    /// open of that service (`HangsInCreation`). Returns how many went.
    pub fn remove_half_created(&self) -> usize {
        use std::os::unix::fs::PermissionsExt;
        let mut files = Vec::new();
        walk(&self.dir, &mut files);
        let mut removed = 0;
        for file in files {
            let Ok(meta) = std::fs::metadata(&file) else {
                continue;
            };
            let age = meta
                .modified()
                .ok()
                .and_then(|m| m.elapsed().ok())
                .unwrap_or_default();
            // Only iceoryx2's write-once files: a node's monitor and lock files are
            // 0600 for good, and removing them would make a live node look dead.
            let write_once = file
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| STATIC_SUFFIXES.iter().any(|s| n.ends_with(s)));
            if write_once
                && meta.permissions().mode() & 0o777 == HALF_CREATED_MODE
                && age >= HALF_CREATED_AGE
                && std::fs::remove_file(&file).is_ok()
            {
                removed += 1;
            }
        }
        removed
    }

    /// Removes the stale resources of every dead iceoryx2 node of this graph.
    pub fn remove_dead_nodes(&self) -> CleanupReport {
        let mut report = CleanupReport::default();
        let listed = iceoryx2::node::Node::<Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                match view.try_remove_stale_resources() {
                    Ok(()) => report.removed += 1,
                    Err(e) => report.failed.push(format!("{e:?}")),
                }
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            report.failed.push(format!("cannot list nodes: {e:?}"));
        }
        report
    }

    /// Every live iceoryx2 node of this graph, sorted.
    pub fn live_nodes(&self) -> Vec<LiveNode> {
        let mut nodes = Vec::new();
        let prefix = format!("lidarflow/{}/", self.graph);
        let _ = iceoryx2::node::Node::<Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state {
                let pid = view
                    .id()
                    .pid::<Service>()
                    .ok()
                    .and_then(|p| u32::try_from(p.value()).ok());
                if let Some(details) = view.details() {
                    if let Some(node) = details.name().as_str().strip_prefix(&prefix) {
                        nodes.push(LiveNode {
                            graph: self.graph.clone(),
                            node: node.to_string(),
                            pid,
                        });
                    }
                }
            }
            CallbackProgression::Continue
        });
        nodes.sort();
        nodes
    }
}

/// The `/dev/shm` files starting with `prefix` that some process this user can see
/// maps (from every `/proc/<pid>/maps`).
fn mapped_shm_files(prefix: &str) -> std::collections::BTreeSet<PathBuf> {
    let needle = format!("{SHM_DIR}/{prefix}");
    let mut mapped = std::collections::BTreeSet::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let is_pid = entry
            .file_name()
            .to_str()
            .is_some_and(|n| n.bytes().all(|b| b.is_ascii_digit()));
        if !is_pid {
            continue;
        }
        let Ok(maps) = std::fs::read_to_string(entry.path().join("maps")) else {
            continue;
        };
        for line in maps.lines() {
            if let Some(at) = line.find(&needle) {
                let path = line[at..].trim_end_matches(" (deleted)");
                mapped.insert(PathBuf::from(path));
            }
        }
    }
    mapped
}

/// Every file below `dir`, recursively.
fn walk(dir: &Path, files: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        match entry.file_type() {
            Ok(t) if t.is_dir() => walk(&path, files),
            Ok(_) => files.push(path),
            Err(_) => {}
        }
    }
}

/// What [`Domain::remove_dead_nodes`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the graph whose resources were removed.
    pub removed: usize,
    /// Dead nodes whose resources could not be removed (permissions, or another
    /// process was cleaning them at the same time), with iceoryx2's reason.
    pub failed: Vec<String>,
}

/// A live iceoryx2 node of some lidarflow graph on this machine.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct LiveNode {
    /// The graph's name.
    pub graph: String,
    /// The node's name (`launcher` for a launcher, `monitor-...` for tools).
    pub node: String,
    /// The process, if iceoryx2 can tell.
    pub pid: Option<u32>,
}

/// Removes the stale resources of every dead node of graph `graph`.
pub fn remove_dead_nodes(graph: &str) -> CleanupReport {
    match Domain::of(graph) {
        Ok(domain) => domain.remove_dead_nodes(),
        Err(e) => CleanupReport {
            removed: 0,
            failed: vec![e.to_string()],
        },
    }
}

/// Every live lidarflow node of this user's graphs, sorted: what runs here, whether or
/// not a launcher supervises it (a `lidarflow node` under systemd too).
pub fn live_nodes() -> Vec<LiveNode> {
    let mut nodes: Vec<LiveNode> = graphs()
        .iter()
        .filter_map(|g| Domain::of(g).ok())
        .flat_map(|d| d.live_nodes())
        .collect();
    nodes.sort();
    nodes
}
