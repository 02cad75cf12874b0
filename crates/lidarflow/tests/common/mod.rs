//! Helpers the launcher's integration tests share: the binary, scratch folders, the
//! report, node processes found in /proc, iceoryx2's files.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The `lidarflow` binary Cargo built for these tests.
pub const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

/// Runs `command` to the end; a failure fails the test with the command, its stdout
/// and its stderr.
pub fn succeed(command: &mut Command) -> Output {
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{command:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `lidarflow ARGS` to the end, which must succeed.
pub fn lidarflow(args: &[&str]) -> Output {
    succeed(Command::new(LIDARFLOW).args(args))
}

/// A scratch folder `lidarflow-TAG-PID` for one test, removed first if a previous run
/// left it.
pub fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `dir/graph.toml`: `name = "TAG-PID"` (a second launcher of a graph name is
/// refused, so each test process gets its own), then `body`. Returns the name and the file.
pub fn graph_file(dir: &Path, tag: &str, body: &str) -> (String, PathBuf) {
    let name = format!("{tag}-{}", std::process::id());
    let path = dir.join("graph.toml");
    std::fs::write(&path, format!("name = \"{name}\"\n{body}")).unwrap();
    (name, path)
}

/// Every iceoryx2 file of graph `graph` (its own root folder and its `/dev/shm`
/// prefix, see `lidarflow_bus::Domain`): exact, whatever else runs on the machine.
pub fn iceoryx2_files(graph: &str) -> Vec<String> {
    lidarflow_bus::Domain::of(graph)
        .unwrap()
        .files()
        .iter()
        .map(|p| p.display().to_string())
        .collect()
}

pub fn stage<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no stage {name} in {report}"))
}

pub fn read_report(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Waits up to 10 s for node `name` of the graph to run; returns its pid.
pub fn wait_for_node(graph: &Path, name: &str) -> i32 {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(pid) = node_pid(graph, name) {
            return pid;
        }
        assert!(Instant::now() < deadline, "{name} never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid of `lidarflow node GRAPH --name NAME`, found in /proc (zombies excluded).
pub fn node_pid(graph: &Path, name: &str) -> Option<i32> {
    let graph = std::fs::canonicalize(graph).unwrap();
    for entry in std::fs::read_dir("/proc").ok()?.filter_map(|e| e.ok()) {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<_> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args.len() >= 5 && args[1] == "node" && Path::new(&args[2]) == graph && args[4] == name {
            return Some(pid);
        }
    }
    None
}

/// The receive queue in bytes of the UDP socket bound to `port` (its line in
/// `/proc/net/udp`: `tx_queue:rx_queue` in hex), or `None` while none is bound.
pub fn udp_receive_queue(port: u16) -> Option<u64> {
    let needle = format!(":{port:04X}");
    std::fs::read_to_string("/proc/net/udp")
        .unwrap()
        .lines()
        .skip(1)
        .find_map(|l| {
            let mut fields = l.split_whitespace();
            let local = fields.nth(1)?;
            let queues = fields.nth(2)?;
            local.ends_with(&needle).then(|| {
                let rx = queues.split(':').nth(1).unwrap();
                u64::from_str_radix(rx, 16).unwrap()
            })
        })
}

/// Waits up to 20 s for a UDP socket on `port` (a live source binds after its
/// consumers have connected, so datagrams sent from then on reach a frame).
pub fn wait_for_udp_port(port: u16) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while udp_receive_queue(port).is_none() {
        assert!(Instant::now() < deadline, "nothing bound udp port {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The variable with which a user runs the tests without some peers on purpose.
pub const ALLOW_SKIP: &str = "LIDARFLOW_ALLOW_SKIP";

/// What a test does when something it needs from outside Rust is missing: with
/// `LIDARFLOW_ALLOW_SKIP=1` it says SKIPPED and the caller returns (true); otherwise it
/// fails, so a summary of "ok" never hides a check that did not run. `./test.sh`
/// installs every peer.
pub fn skip_or_fail(missing: &str) -> bool {
    if std::env::var(ALLOW_SKIP).is_ok_and(|v| v == "1") {
        eprintln!("SKIPPED ({ALLOW_SKIP}=1): {missing}");
        return true;
    }
    panic!(
        "{missing}.\n`./test.sh` installs what the tests need; or set {ALLOW_SKIP}=1 to \
         skip this test on purpose"
    );
}

/// A port for a node of this test process to listen on (TCP and UDP both free now).
///
/// Picking one by binding port 0 and letting the node bind it later raced every other
/// program that binds port 0 meanwhile: the kernel hands out exactly those ephemeral
/// ports (32768-60999). These come from below that range, 40 per test process chosen
/// by its pid (every test of `e2e` is one process), so only a program that asks for one
/// by number could take it.
pub fn test_port() -> u16 {
    use std::sync::atomic::{AtomicU16, Ordering};
    const PER_PROCESS: u16 = 40;
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let base = 10_000 + (std::process::id() % 500) as u16 * PER_PROCESS;
    loop {
        let slot = NEXT.fetch_add(1, Ordering::Relaxed);
        assert!(
            slot < PER_PROCESS,
            "a test process takes at most {PER_PROCESS} ports"
        );
        let port = base + slot;
        let free = std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
            && std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok();
        if free {
            return port;
        }
    }
}

/// `lidarflow run GRAPH --quiet --report REPORT EXTRA...`, its output piped.
///
/// Its SIGINT starts at the default action whatever this test inherited: a test run
/// from a script's background job (no job control) inherits SIGINT ignored, and an
/// ignored SIGINT that arrives before `lidarflow run` blocks it (its first
/// milliseconds) is discarded by the kernel, so the run went on to its `--duration`
/// (the rare early-SIGINT "hang" of the reliability issue's repeated suite runs).
pub fn start_run(graph: &Path, report: &Path, extra: &[&str]) -> Child {
    start_run_sigint(graph, report, extra, false)
}

/// [`start_run`], with SIGINT ignored at the start when `sigint_ignored` (as a script's
/// background job starts), else at its default action.
pub fn start_run_sigint(
    graph: &Path,
    report: &Path,
    extra: &[&str],
    sigint_ignored: bool,
) -> Child {
    let mut command = Command::new(LIDARFLOW);
    sigint_at_start(&mut command, sigint_ignored);
    command
        .arg("run")
        .arg(graph)
        .arg("--quiet")
        .arg("--report")
        .arg(report)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Makes `command`'s process start with SIGINT ignored or at its default action,
/// whatever this test inherited (see [`start_run`]).
#[allow(unsafe_code)]
pub fn sigint_at_start(command: &mut Command, ignored: bool) {
    use nix::sys::signal::{signal, SigHandler, Signal};
    use std::os::unix::process::CommandExt;
    let handler = if ignored {
        SigHandler::SigIgn
    } else {
        SigHandler::SigDfl
    };
    // SAFETY: between fork and exec the closure only calls signal(2), which is
    // async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            signal(Signal::SIGINT, handler).map_err(std::io::Error::from)?;
            Ok(())
        });
    }
}

/// Waits up to `limit` for `child` to end (killing it and failing past that): its exit
/// code and its stdout and stderr.
pub fn finish(child: Child, limit: Duration) -> (i32, String) {
    let start = Instant::now();
    let mut child = child;
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > limit {
            let where_ = stacks(child.id());
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "lidarflow run did not finish within {limit:?}; its output:\n{}{}\nits threads:\n{where_}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// Where process `pid`'s threads are, for a test that gives up waiting on it: gdb's
/// backtraces when gdb is installed, else each thread's kernel wait channel.
pub fn stacks(pid: u32) -> String {
    let gdb = Command::new("gdb")
        .args([
            "-p",
            &pid.to_string(),
            "-batch",
            "-ex",
            "thread apply all bt",
        ])
        .output();
    if let Ok(out) = gdb {
        if out.status.success() {
            return String::from_utf8_lossy(&out.stdout).into_owned();
        }
    }
    let mut text = String::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for task in tasks.filter_map(|t| t.ok()) {
            let read = |f: &str| std::fs::read_to_string(task.path().join(f)).unwrap_or_default();
            text.push_str(&format!(
                "{} {} {}\n",
                read("comm").trim(),
                read("wchan"),
                read("stat")
            ));
        }
    }
    text
}

/// Two network namespaces (two "computers") and the veth pair between them, each end
/// with its address (a /24); removed on drop. Needs root and iproute2's `ip`.
pub struct Namespaces {
    /// The first host's namespace.
    pub a: String,
    /// The second host's namespace.
    pub b: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out: Output = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip`: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Namespaces {
    /// `lf-<tag>-<pid>` for each of `tags`, at `ips`.
    pub fn create(tags: [&str; 2], ips: [&str; 2]) -> Result<Self, String> {
        let pid = std::process::id();
        let ns = Self {
            a: format!("lf-{}-{pid}", tags[0]),
            b: format!("lf-{}-{pid}", tags[1]),
        };
        // Interface names are at most 15 characters.
        let (va, vb) = (
            format!("lf{}{}", &tags[0][..1], pid % 100_000),
            format!("lf{}{}", &tags[1][..1], pid % 100_000),
        );
        ip(&["netns", "add", &ns.a])?;
        ip(&["netns", "add", &ns.b])?;
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        ip(&["link", "set", &va, "netns", &ns.a])?;
        ip(&["link", "set", &vb, "netns", &ns.b])?;
        for (space, dev, addr) in [(&ns.a, &va, ips[0]), (&ns.b, &vb, ips[1])] {
            ip(&[
                "-n",
                space,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                dev,
            ])?;
            ip(&["-n", space, "link", "set", dev, "up"])?;
            ip(&["-n", space, "link", "set", "lo", "up"])?;
        }
        Ok(ns)
    }

    /// `program` to run inside namespace `ns`.
    pub fn command(ns: &str, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and with it the pair.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}
