//! Frames of points (or of any other [`Item`], such as cluster boxes): loan, write
//! once, send; receive in place.

use std::cell::Cell;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::LoanError;
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, ServiceName};
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2_bb_posix::file_descriptor_set::{
    FileDescriptorSet, FileDescriptorSetWaitError, FileEvent,
};
use lidarflow_cloud::{ClusterBox, FrameHeader, FramePose, ImuSample, Point, StageStamp};
use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use lidarflow_profile::clock::monotonic_ns;

use crate::topic::{MAX_BORROWED, MAX_LOANED};
use crate::{Node, OpenError, Service, TopicSpec};

/// What a topic's frames are slices of: points, or cluster boxes. The name is the last
/// part of the service name (`lidarflow/{graph}/{node}/{TOPIC}`).
///
/// Sealed: a loaned frame's places are taken as they are in shared memory
/// (`crate::loan`), so every bit pattern must be a valid item; the four items are
/// structs of integers and floats.
pub trait Item: sealed::Sealed + Debug + Copy + Default + ZeroCopySend + 'static {
    /// Service name suffix.
    const TOPIC: &'static str;
}

mod sealed {
    /// Only this crate's items (see [`super::Item`]).
    pub trait Sealed {}
    impl Sealed for lidarflow_cloud::Point {}
    impl Sealed for lidarflow_cloud::ClusterBox {}
    impl Sealed for lidarflow_cloud::FramePose {}
    impl Sealed for lidarflow_cloud::ImuSample {}
}

impl Item for Point {
    const TOPIC: &'static str = "points";
}

impl Item for ClusterBox {
    const TOPIC: &'static str = "boxes";
}

impl Item for FramePose {
    const TOPIC: &'static str = "poses";
}

impl Item for ImuSample {
    const TOPIC: &'static str = "imu";
}

/// A node's output of point frames.
pub type FramePublisher = ItemPublisher<Point>;
/// A node's input of point frames.
pub type FrameSubscriber = ItemSubscriber<Point>;
/// A received point frame.
pub type Frame = ItemFrame<Point>;
/// A point frame being filled in shared memory.
pub type FrameWriter<'p> = ItemWriter<'p, Point>;
/// A received point frame with its hop accounting.
pub type Received = ItemReceived<Point>;
/// A clusterer's output of box frames.
pub type BoxPublisher = ItemPublisher<ClusterBox>;
/// A subscription to a clusterer's boxes.
pub type BoxSubscriber = ItemSubscriber<ClusterBox>;
/// A mapper's output of poses (one per frame).
pub type PosePublisher = ItemPublisher<FramePose>;
/// A subscription to a mapper's poses.
pub type PoseSubscriber = ItemSubscriber<FramePose>;
/// An Ouster source's IMU samples, one per message.
pub type ImuPublisher = ItemPublisher<ImuSample>;
/// A reader of an Ouster source's IMU samples.
pub type ImuSubscriber = ItemSubscriber<ImuSample>;

/// A frame operation that failed on the hot path; small and `Copy`, counted by the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The frame has more points than the topic was sized for.
    #[error("frame of {len} points exceeds the topic's maximum of {max}")]
    TooLarge {
        /// Points in the frame.
        len: usize,
        /// The topic's `max_points`.
        max: usize,
    },
    /// No shared-memory sample was free (subscribers hold them all) or loaning failed.
    #[error("cannot loan a shared-memory sample: {0:?}")]
    Loan(LoanError),
    /// iceoryx2 could not deliver the sample.
    #[error("cannot send the frame to its subscribers")]
    Send,
    /// iceoryx2 could not take a sample from the subscriber queue.
    #[error("cannot receive a frame")]
    Receive,
    /// The wake-up event could not be sent or waited on.
    #[error("cannot signal or wait for the frame event")]
    Event,
}

fn service_name(name: &str) -> Result<ServiceName, OpenError> {
    ServiceName::new(name).map_err(|e| OpenError::Service {
        service: name.to_string(),
        reason: format!("invalid service name: {e:?}"),
    })
}

fn port_error<'a>(port: &'static str, service: &'a str) -> impl Fn(String) -> OpenError + 'a {
    move |reason| OpenError::Port {
        port,
        service: service.to_string(),
        reason,
    }
}

/// A frames service's port factory.
type ItemsFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, [T], FrameHeader>;

/// The wake-up event service's port factory.
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Service>;

/// Opens (or creates) the frames service and its event service, sized from `spec`.
fn open_services<T: Item>(
    node: &Node,
    spec: &TopicSpec,
) -> Result<(ItemsFactory<T>, EventFactory), OpenError> {
    let name_str = spec.service::<T>();
    let name = service_name(&name_str)?;
    let service_error = |reason: String| OpenError::Service {
        service: name_str.clone(),
        reason,
    };
    let pubsub = node
        .service_builder(&name)
        .publish_subscribe::<[T]>()
        .user_header::<FrameHeader>()
        .max_publishers(1)
        .max_subscribers(spec.max_subscribers())
        .max_nodes(spec.max_nodes())
        .subscriber_max_buffer_size(spec.buffer)
        .subscriber_max_borrowed_samples(MAX_BORROWED)
        .history_size(0)
        .enable_safe_overflow(!spec.lossless)
        .open_or_create()
        .map_err(|e| service_error(format!("{e:?}")))?;
    let event = node
        .service_builder(&name)
        .event()
        .max_notifiers(1)
        .max_listeners(spec.max_subscribers())
        .max_nodes(spec.max_nodes())
        .open_or_create()
        .map_err(|e| service_error(format!("{e:?}")))?;
    Ok((pubsub, event))
}

/// A node's output: loans frames in shared memory and wakes the subscribers.
pub struct ItemPublisher<T: Item> {
    service: ItemsFactory<T>,
    publisher: Publisher<Service, [T], FrameHeader>,
    notifier: Notifier<Service>,
    node_id: u32,
    max_points: usize,
    published: Cell<u32>,
}

impl<T: Item> ItemPublisher<T> {
    /// Creates the publisher of `spec`'s topic for node `node_id`.
    pub fn create(node: &Node, spec: &TopicSpec, node_id: u32) -> Result<Self, OpenError> {
        let (pubsub, event) = open_services::<T>(node, spec)?;
        let service = spec.service::<T>();
        let publisher = pubsub
            .publisher_builder()
            .initial_max_slice_len(spec.max_points.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(MAX_LOANED)
            .backpressure_strategy(if spec.lossless {
                BackpressureStrategy::RetryUntilDelivered
            } else {
                BackpressureStrategy::DiscardData
            })
            .create()
            .map_err(|e| port_error("publisher", &service)(format!("{e:?}")))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| port_error("notifier", &service)(format!("{e:?}")))?;
        Ok(Self {
            service: pubsub,
            publisher,
            notifier,
            node_id,
            max_points: spec.max_points,
            published: Cell::new(0),
        })
    }

    /// Subscribers connected to the topic now (consumers and monitors).
    pub fn subscribers(&self) -> usize {
        use iceoryx2::prelude::PortFactory;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Most points one frame may carry.
    pub fn max_points(&self) -> usize {
        self.max_points
    }

    /// Wakes every subscriber without sending a frame: a new (or restarted) producer
    /// does this so idle consumers look at it, and say they are connected, at once
    /// rather than at their next timed wake-up.
    pub fn wake_subscribers(&self) {
        // A failed notification only leaves the consumers to their next wake-up.
        let _ = self.notifier.notify();
    }

    /// Sets up the shared-memory connections to every subscriber now, instead of at the
    /// first send (a batch producer calls it once its consumers have subscribed).
    pub fn connect(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        // A failed connection is retried by every send, which reports it.
        let _ = self.publisher.update_connections();
    }

    /// Publishes a frame of `len` points written by `point(i)` straight into shared
    /// memory, with `header` plus this stage's stamp (received at `received_ns`,
    /// published now). Returns the header as sent.
    pub fn publish_fn(
        &self,
        header: &FrameHeader,
        received_ns: u64,
        len: usize,
        point: impl FnMut(usize) -> T,
    ) -> Result<FrameHeader, FrameError> {
        if len > self.max_points {
            return Err(FrameError::TooLarge {
                len,
                max: self.max_points,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(FrameError::Loan)?;
        let sample = sample.write_from_fn(point);
        self.finish(sample, header, received_ns, len)
    }

    /// Publishes a frame whose points are `points` (one memcpy into shared memory: the
    /// stage's single write of its output).
    pub fn publish_slice(
        &self,
        header: &FrameHeader,
        received_ns: u64,
        points: &[T],
    ) -> Result<FrameHeader, FrameError> {
        if points.len() > self.max_points {
            return Err(FrameError::TooLarge {
                len: points.len(),
                max: self.max_points,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(points.len())
            .map_err(FrameError::Loan)?;
        let sample = sample.write_from_slice(points);
        self.finish(sample, header, received_ns, points.len())
    }

    /// Loans a frame of `max_points` places to fill point by point (a decoder filling
    /// a revolution packet by packet); only the pushed points are published.
    ///
    /// The places are not initialised first (`crate::loan`): the stage's write into the
    /// sample is the only one. A place not yet written holds an earlier frame's bytes,
    /// which no reader sees (they read `point_count` points).
    pub fn loan_frame(&self) -> Result<ItemWriter<'_, T>, FrameError> {
        let sample = self
            .publisher
            .loan_slice_uninit(self.max_points)
            .map_err(FrameError::Loan)?;
        Ok(ItemWriter {
            sample: crate::loan::places(sample),
            len: 0,
            publisher: self,
        })
    }

    fn finish(
        &self,
        mut sample: SampleMut<Service, [T], FrameHeader>,
        header: &FrameHeader,
        received_ns: u64,
        len: usize,
    ) -> Result<FrameHeader, FrameError> {
        let out = sample.user_header_mut();
        *out = *header;
        out.point_count = len as u32;
        let output_index = self.published.get();
        out.push_stamp(StageStamp {
            node_id: self.node_id,
            output_index,
            received_ns,
            published_ns: monotonic_ns(),
        });
        let sent = *out;
        sample.send().map_err(|_| FrameError::Send)?;
        self.published.set(output_index.wrapping_add(1));
        self.notifier.notify().map_err(|_| FrameError::Event)?;
        Ok(sent)
    }
}

/// A frame being filled in shared memory, point by point.
pub struct ItemWriter<'p, T: Item> {
    sample: SampleMut<Service, [T], FrameHeader>,
    len: usize,
    publisher: &'p ItemPublisher<T>,
}

impl<T: Item> ItemWriter<'_, T> {
    /// Appends an item; false (and nothing written) when the frame is full.
    #[inline]
    pub fn push(&mut self, point: T) -> bool {
        match self.sample.payload_mut().get_mut(self.len) {
            Some(place) => {
                *place = point;
                self.len += 1;
                true
            }
            None => false,
        }
    }

    /// Points pushed so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no point has been pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The items pushed so far, for a stage that edits them in place before sending.
    pub fn points_mut(&mut self) -> &mut [T] {
        &mut self.sample.payload_mut()[..self.len]
    }

    /// The places after the items pushed so far, for a producer that writes items in
    /// place (a decoder emitting a column at a time) and then [`commit`](Self::commit)s
    /// how many it wrote: no staging buffer, no copy.
    pub fn spare_mut(&mut self) -> &mut [T] {
        let len = self.len;
        &mut self.sample.payload_mut()[len..]
    }

    /// Appends the first `n` places of the last [`spare_mut`](Self::spare_mut) slice
    /// (capped at the capacity).
    pub fn commit(&mut self, n: usize) {
        let capacity = self.sample.payload().len();
        self.len = (self.len + n).min(capacity);
    }

    /// Lets `write` fill the frame's places directly (all `max_points` of them) and
    /// keeps the first `n` it reports: for a stage whose algorithm writes its output
    /// into a slice (a filter, the ground segmenter). `n` is capped at the capacity.
    pub fn fill<E>(
        &mut self,
        write: impl FnOnce(&mut [T]) -> Result<usize, E>,
    ) -> Result<usize, E> {
        let places = self.sample.payload_mut();
        let n = write(places)?.min(places.len());
        self.len = n;
        Ok(n)
    }

    /// Publishes the pushed points with `header` and this stage's stamp.
    pub fn send(self, header: &FrameHeader, received_ns: u64) -> Result<FrameHeader, FrameError> {
        self.publisher
            .finish(self.sample, header, received_ns, self.len)
    }
}

/// A received frame, read in place in shared memory; dropping it returns the sample.
pub struct ItemFrame<T: Item>(Sample<Service, [T], FrameHeader>);

impl<T: Item> ItemFrame<T> {
    /// The frame's header as its producer sent it.
    pub fn header(&self) -> &FrameHeader {
        self.0.user_header()
    }

    /// The frame's points: the first `point_count` of the sample (a frame filled with
    /// [`FramePublisher::loan_frame`] carries unused places after them).
    pub fn points(&self) -> &[T] {
        let payload = self.0.payload();
        let len = (self.0.user_header().point_count as usize).min(payload.len());
        &payload[..len]
    }
}

/// What [`FrameSubscriber::receive`] found.
pub struct ItemReceived<T: Item> {
    /// The frame.
    pub frame: ItemFrame<T>,
    /// Frames the producer published between the previous frame received and this
    /// one that this subscriber never got (its buffer overflowed): losses on this hop.
    pub dropped: u64,
    /// True when the producer's output count went backwards: it restarted.
    pub producer_restarted: bool,
}

/// A node's input: wakes on the producer's event and reads frames in place.
pub struct ItemSubscriber<T: Item> {
    service: ItemsFactory<T>,
    subscriber: Subscriber<Service, [T], FrameHeader>,
    listener: Listener<Service>,
    /// The listener's descriptor, for [`Self::wait`]'s select(2), set up once (`None`
    /// when the descriptor is beyond select's 1024: the listener's own wait then).
    wake: Option<FileDescriptorSet>,
    /// In a cell so a receive takes `&self`: a fan-in wait ([`crate::AnyInput`]) holds
    /// the listeners while the node receives.
    last_output_index: Cell<Option<u32>>,
}

impl<T: Item> ItemSubscriber<T> {
    /// Subscribes to `spec`'s topic with a buffer of `buffer` frames (at most the
    /// topic's `spec.buffer`).
    pub fn create(node: &Node, spec: &TopicSpec, buffer: usize) -> Result<Self, OpenError> {
        let (pubsub, event) = open_services::<T>(node, spec)?;
        let service = spec.service::<T>();
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, spec.buffer))
            .create()
            .map_err(|e| port_error("subscriber", &service)(format!("{e:?}")))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| port_error("listener", &service)(format!("{e:?}")))?;
        let set = FileDescriptorSet::new();
        // A process with over a thousand open files: select(2) cannot take the
        // descriptor, and the listener's own wait serves.
        let in_set = crate::wait::selectable(&listener)
            && set.add(&listener).is_ok_and(|guard| {
                // The guard would take the descriptor out of the set when dropped; the
                // set lives beside the listener (same struct, same lifetime) and only
                // reads the descriptor's number, so the descriptor stays in it for good.
                std::mem::forget(guard);
                true
            });
        let wake = in_set.then_some(set);
        Ok(Self {
            service: pubsub,
            subscriber,
            listener,
            wake,
            last_output_index: Cell::new(None),
        })
    }

    /// Publishers of the topic now (0 before the producer has started, 1 after).
    pub fn publishers(&self) -> usize {
        use iceoryx2::prelude::PortFactory;
        self.service.dynamic_config().number_of_publishers()
    }

    /// Looks at the topic's publishers now, setting up the connection to a new one
    /// (what a receive does first); see [`crate::ReadyNotifier`] for why a batch
    /// consumer does this before its producer sends.
    pub fn connect(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        // A failed connection is retried by every receive, which reports it.
        let _ = self.subscriber.update_connections();
    }

    /// The topic's service name, for messages.
    pub fn service_name(&self) -> String {
        use iceoryx2::prelude::PortFactory;
        self.service.name().to_string()
    }

    /// The event listener, for attaching to a `WaitSet`.
    pub fn listener(&self) -> &Listener<Service> {
        &self.listener
    }

    /// Blocks until the producer signals a frame, a signal arrives or `timeout` passes,
    /// consuming every pending notification. Callers then drain with
    /// [`receive`](Self::receive), since several frames may have arrived for one
    /// wake-up.
    ///
    /// One select(2) on the listener's descriptor, then non-blocking reads of its
    /// notifications: 3 system calls per wake-up with one frame. The listener's own
    /// `timed_wait` made 7 (it switches its socket between blocking and non-blocking
    /// and sets a receive timeout around every blocking read); the socket now stays
    /// non-blocking. `bench/README.md` (hop-latency, `listener` mode) measures both.
    pub fn wait(&self, timeout: Duration) -> Result<(), FrameError> {
        let Some(wake) = &self.wake else {
            return self.wait_on_listener(timeout);
        };
        if !timeout.is_zero() {
            match wake.timed_wait(timeout, FileEvent::Read, |_| {}) {
                Ok(_) | Err(FileDescriptorSetWaitError::Interrupt) => {}
                Err(_) => return Err(FrameError::Event),
            }
        }
        self.clear_events()
    }

    /// The wait iceoryx2's listener does itself (`timed_wait`): [`Self::wait`]'s when
    /// select(2) cannot take the descriptor, and the baseline of the hop benchmark
    /// (`hop-latency --modes listener`).
    pub fn wait_on_listener(&self, timeout: Duration) -> Result<(), FrameError> {
        // iceoryx2 would take a zero timeout as "block forever" (see `ReadyListener::wait`).
        let waited = if timeout.is_zero() {
            self.listener.try_wait(|_| {})
        } else {
            self.listener.timed_wait(|_| {}, timeout)
        };
        waited.map(|_| ()).map_err(|_| FrameError::Event)
    }

    /// Consumes pending notifications without blocking (after a `WaitSet` wake-up).
    pub fn clear_events(&self) -> Result<(), FrameError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|_| FrameError::Event)
    }

    /// Takes the next frame, if one is queued, and accounts for frames lost on the
    /// hop (gaps in the producer's output index).
    pub fn receive(&self) -> Result<Option<ItemReceived<T>>, FrameError> {
        let Some(sample) = self.subscriber.receive().map_err(|_| FrameError::Receive)? else {
            return Ok(None);
        };
        let index = sample
            .user_header()
            .last_stamp()
            .map_or(0, |s| s.output_index);
        let (dropped, producer_restarted) = match self.last_output_index.get() {
            // Wrapping distance: a gap of less than half the range is a gap, more is a
            // counter that went back (a restarted producer).
            Some(last) => match index.wrapping_sub(last) {
                0 => (0, true),
                step if step <= u32::MAX / 2 => (u64::from(step - 1), false),
                _ => (0, true),
            },
            None => (0, false),
        };
        self.last_output_index.set(Some(index));
        Ok(Some(ItemReceived {
            frame: ItemFrame(sample),
            dropped,
            producer_restarted,
        }))
    }
}
