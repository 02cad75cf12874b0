//! The batch-replay handshake: each consumer says it is connected to its input's
//! publisher, and the producer sends its first frame only when every consumer has.
//!
//! iceoryx2 0.10 can lose, for good, the samples a publisher sent before a subscriber
//! first looked at that publisher (its first `receive` or `update_connections` after the
//! publisher appeared): a two-frame Ouster batch replay whose consumers got nothing in
//! 1 to 2 runs of 20 when the producer sent as soon as its consumers had subscribed.
//! Counting subscribers is not enough (a subscriber is counted as soon as it exists,
//! before it has looked), and the fixed 250 ms wait used before this only narrowed the
//! window (a consumer descheduled or busy for longer, e.g. on a loaded machine, still
//! looked late). So the consumer itself signals, on an event service beside the topic,
//! with its node id as the event id, after it has looked; with this handshake the same
//! replay delivered every frame in 30 of 30 runs alone and 30 of 30 three at a time.

use std::collections::BTreeSet;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::EventId;

use crate::{Node, OpenError, Service, TopicSpec};

type ReadyFactory = iceoryx2::service::port_factory::event::PortFactory<Service>;

/// The service name: `lidarflow/{graph}/{node}/ready` (the producer's node).
fn open(node: &Node, spec: &TopicSpec) -> Result<(ReadyFactory, String), OpenError> {
    let service = format!("lidarflow/{}/{}/ready", spec.graph, spec.node);
    let fail = |reason: String| OpenError::Service {
        service: service.clone(),
        reason,
    };
    let name = iceoryx2::prelude::ServiceName::new(&service).map_err(|e| fail(format!("{e:?}")))?;
    let factory = node
        .service_builder(&name)
        .event()
        .max_notifiers(spec.max_subscribers())
        .max_listeners(1)
        .max_nodes(spec.max_nodes())
        // Consumers signal with their node id (below MAX_NODE_IDS).
        .event_id_max_value(crate::MAX_NODE_IDS)
        .open_or_create()
        .map_err(|e| fail(format!("{e:?}")))?;
    Ok((factory, service))
}

/// The producer's side: which consumers have said they are connected.
pub struct ReadyListener {
    listener: Listener<Service>,
    ready: BTreeSet<usize>,
}

impl ReadyListener {
    /// Listens for the consumers of the topic `spec` describes.
    pub fn create(node: &Node, spec: &TopicSpec) -> Result<Self, OpenError> {
        let (factory, service) = open(node, spec)?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "ready listener",
                service,
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            listener,
            ready: BTreeSet::new(),
        })
    }

    /// Waits up to `timeout` for signals (a zero timeout only looks); returns how many
    /// distinct consumers have signalled so far.
    pub fn wait(&mut self, timeout: Duration) -> usize {
        let ready = &mut self.ready;
        // A zero timeout must not reach `timed_wait`: iceoryx2 sets it as the socket's
        // SO_RCVTIMEO, where zero means "block forever" (a live source whose only
        // consumer could not start blocked here, in its start-up warning, for good).
        let _ = if timeout.is_zero() {
            self.listener.try_wait(|a| {
                ready.insert(a.id.as_value());
            })
        } else {
            self.listener.timed_wait(
                |a| {
                    ready.insert(a.id.as_value());
                },
                timeout,
            )
        };
        self.ready.len()
    }
}

/// The consumer's side: says "connected" to its input's producer.
pub struct ReadyNotifier {
    notifier: Notifier<Service>,
    id: usize,
}

impl ReadyNotifier {
    /// A notifier for consumer `consumer_id` of the topic `spec` describes.
    pub fn create(node: &Node, spec: &TopicSpec, consumer_id: usize) -> Result<Self, OpenError> {
        let (factory, service) = open(node, spec)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "ready notifier",
                service,
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            notifier,
            id: consumer_id,
        })
    }

    /// Signals the producer (again: harmless, the producer counts distinct ids).
    pub fn signal(&self) {
        let _ = self
            .notifier
            .notify_with_custom_event_id(EventId::new(self.id));
    }
}
