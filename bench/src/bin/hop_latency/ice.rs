//! The iceoryx2 side: lidarflow-bus frames, exactly as a lidarflow node sends them.

use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use iceoryx2::prelude::{CallbackProgression, ServiceName, SignalHandlingMode, WaitSetBuilder};
use lidarflow_bus::{FramePublisher, FrameSubscriber, Received, Service, TopicSpec};
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_profile::clock::monotonic_ns;

use crate::child::{say_ready, IDLE_TIMEOUT};
use crate::record::{ChildReport, Recorder};
use crate::{Mode, Pacer, SubscribeArgs};

/// Frames the subscriber's queue holds: the publisher is paced, so one frame is in
/// flight at a time; two leave room for scheduling jitter without overwriting.
const SUBSCRIBER_BUFFER: usize = 2;

/// How long one blocking wait lasts before the idle timeout is checked again.
const WAIT_SLICE: Duration = Duration::from_millis(100);

/// Spins between two looks at the clock for the idle timeout in poll mode.
const SPINS_PER_CLOCK_CHECK: u32 = 4096;

/// The frame's points the publisher writes every time: a deterministic pattern, with
/// the sequence stamped into the first and last point so the subscriber can check it.
pub fn prepared_points(count: usize) -> Vec<Point> {
    (0..count)
        .map(|i| Point {
            x: (i % 1000) as f32 * 0.01,
            y: (i / 1000) as f32 * 0.01,
            z: -1.5,
            intensity: (i % 256) as u16,
            ring: (i % 128) as u8,
            return_index: 0,
            time_offset_ns: i as u32,
            cluster: 0,
            label: 0,
            sensor: 0,
        })
        .collect()
}

/// Stamps `sequence` into the first and last point (`time_offset_ns`).
pub fn stamp_sequence(points: &mut [Point], sequence: u64) {
    if let Some(first) = points.first_mut() {
        first.time_offset_ns = sequence as u32;
    }
    if let Some(last) = points.last_mut() {
        last.time_offset_ns = sequence as u32;
    }
}

fn carries_sequence(points: &[Point], sequence: u64, expected_len: usize) -> bool {
    let stamp = sequence as u32;
    points.len() == expected_len
        && points.first().is_some_and(|p| p.time_offset_ns == stamp)
        && points.last().is_some_and(|p| p.time_offset_ns == stamp)
}

/// The topic of one run: one publisher, one consumer, sized for exactly `points`.
fn spec(graph: &str, topic: &str, points: usize) -> TopicSpec {
    TopicSpec {
        graph: graph.to_string(),
        node: topic.to_string(),
        max_points: points,
        consumers: 1,
        buffer: SUBSCRIBER_BUFFER,
        lossless: false,
    }
}

/// The parent's side.
pub struct Publisher {
    publisher: FramePublisher,
}

impl Publisher {
    pub fn create(
        node: &lidarflow_bus::Node,
        graph: &str,
        topic: &str,
        points: usize,
    ) -> Result<Self> {
        let publisher = FramePublisher::create(node, &spec(graph, topic, points), 0)?;
        Ok(Self { publisher })
    }

    /// Sends `total` frames of `points`, paced. The latency clock starts right before
    /// the loan: `publish_slice` loans a sample, copies the points into it (the one
    /// write of the payload), stamps `published_ns`, sends and notifies.
    pub fn run(&self, mut points: Vec<Point>, total: u64, pacer: &mut Pacer<'_>) -> Result<()> {
        for sequence in 0..total {
            pacer.wait_for_next()?;
            stamp_sequence(&mut points, sequence);
            let mut header = FrameHeader {
                sequence,
                ..FrameHeader::default()
            };
            let start_ns = monotonic_ns();
            header.source_complete_ns = start_ns;
            self.publisher
                .publish_slice(&header, start_ns, &points)
                .with_context(|| format!("publishing frame {sequence}"))?;
        }
        Ok(())
    }
}

/// Records one received frame, stamped the moment `receive()` handed it over.
/// Hands every frame queued on `subscriber` to [`handle`], noting when the last came in
/// `last_frame`; true once the run's last frame is in.
fn drain(
    subscriber: &FrameSubscriber,
    points: usize,
    recorder: &mut Recorder,
    last_frame: &mut Instant,
) -> Result<bool> {
    while let Some(received) = subscriber.receive()? {
        let now_ns = monotonic_ns();
        *last_frame = Instant::now();
        let sequence = handle(&received, now_ns, points, recorder);
        if recorder.is_last(sequence) {
            return Ok(true);
        }
    }
    Ok(false)
}

fn handle(received: &Received, now_ns: u64, points: usize, recorder: &mut Recorder) -> u64 {
    let header = received.frame.header();
    // `published_ns`: stamped after the copy into the sample, right before send.
    let written_ns = header
        .last_stamp()
        .map_or(header.source_complete_ns, |s| s.published_ns);
    let ok = carries_sequence(received.frame.points(), header.sequence, points);
    recorder.record(
        header.sequence,
        header.source_complete_ns,
        written_ns,
        now_ns,
        ok,
    );
    header.sequence
}

/// The child's side: subscribes, says ready, records until the last frame or idle.
pub fn subscribe(args: &SubscribeArgs, mut recorder: Recorder) -> Result<ChildReport> {
    let node_name = format!("subscriber-{}", args.endpoint);
    let node = lidarflow_bus::open_node(&args.graph, &node_name, false)?;
    let spec = spec(&args.graph, &args.endpoint, args.points);
    let subscriber = FrameSubscriber::create(&node, &spec, SUBSCRIBER_BUFFER)?;
    let points = args.points;
    let mut last_frame = Instant::now();
    let wait = match args.mode {
        Mode::Sleep | Mode::Listener => {
            let own_select = args.mode == Mode::Sleep;
            say_ready()?;
            'frames: loop {
                if own_select {
                    subscriber.wait(WAIT_SLICE)?;
                } else {
                    subscriber.wait_on_listener(WAIT_SLICE)?;
                }
                if drain(&subscriber, points, &mut recorder, &mut last_frame)? {
                    break 'frames;
                }
                if last_frame.elapsed() > IDLE_TIMEOUT {
                    break;
                }
            }
            if own_select {
                "FrameSubscriber::wait (select(2) on the event listener's descriptor), then receive()"
            } else {
                "the event listener's timed_wait (iceoryx2's own), then receive()"
            }
        }
        Mode::Waitset => {
            // `FrameSubscriber::listener()` borrows the subscriber, and `receive()`
            // needs it mutably, so the WaitSet gets a second listener on the topic's
            // event service. The subscriber's own listener is then never read: after
            // its first wake-up iceoryx2 stops sending it datagrams (it stays
            // "notified"), so it costs the publisher nothing.
            let service = ServiceName::new(&spec.points_service())
                .map_err(|e| anyhow!("service name: {e:?}"))?;
            let event = node
                .service_builder(&service)
                .event()
                .open()
                .map_err(|e| anyhow!("cannot open the event service: {e:?}"))?;
            let listener = event
                .listener_builder()
                .create()
                .map_err(|e| anyhow!("cannot create a listener: {e:?}"))?;
            let waitset = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Service>()
                .map_err(|e| anyhow!("cannot create a WaitSet: {e:?}"))?;
            let _guard = waitset
                .attach_notification(&listener)
                .map_err(|e| anyhow!("cannot attach to the WaitSet: {e:?}"))?;
            say_ready()?;
            'frames: loop {
                waitset
                    .wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        WAIT_SLICE,
                    )
                    .map_err(|e| anyhow!("WaitSet wait: {e:?}"))?;
                listener
                    .try_wait(|_| {})
                    .map_err(|e| anyhow!("listener: {e:?}"))?;
                if drain(&subscriber, points, &mut recorder, &mut last_frame)? {
                    break 'frames;
                }
                if last_frame.elapsed() > IDLE_TIMEOUT {
                    break;
                }
            }
            "iceoryx2 WaitSet (listener attached), then receive()"
        }
        Mode::Fanin => {
            // A merge node's wait: the measured topic and a second input that stays
            // idle (no publisher), both listeners in one select(2).
            let idle = self::spec(&args.graph, &format!("{}-idle", args.endpoint), 1);
            let subscribers = vec![
                subscriber,
                FrameSubscriber::create(&node, &idle, SUBSCRIBER_BUFFER)?,
            ];
            say_ready()?;
            lidarflow_bus::with_any_input(&subscribers, |any| -> Result<()> {
                'frames: loop {
                    any.wait(WAIT_SLICE)?;
                    for input in any.subscribers() {
                        if drain(input, points, &mut recorder, &mut last_frame)? {
                            break 'frames;
                        }
                    }
                    if last_frame.elapsed() > IDLE_TIMEOUT {
                        break;
                    }
                }
                Ok(())
            })??;
            "lidarflow_bus::AnyInput over two inputs (one idle), then receive() on each"
        }
        Mode::Poll => {
            // The event listener is never read: iceoryx2 then sends it one datagram and
            // skips the syscall for every later notify, as a polling design would.
            say_ready()?;
            let mut spins = 0u32;
            loop {
                if let Some(received) = subscriber.receive()? {
                    let now_ns = monotonic_ns();
                    last_frame = Instant::now();
                    let sequence = handle(&received, now_ns, points, &mut recorder);
                    if recorder.is_last(sequence) {
                        break;
                    }
                    continue;
                }
                std::hint::spin_loop();
                spins += 1;
                if spins >= SPINS_PER_CLOCK_CHECK {
                    spins = 0;
                    if last_frame.elapsed() > IDLE_TIMEOUT {
                        break;
                    }
                }
            }
            "busy loop on FrameSubscriber::receive()"
        }
    };
    Ok(recorder.finish(wait))
}
