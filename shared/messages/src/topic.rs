//! Topics: a publish-subscribe service paired with an event service of the same name, so that
//! a subscriber can sleep until the publisher wakes it. Every topic's name and settings live
//! here, so that whichever process creates a service creates it the same way.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{ReceiveError, SendError};
use iceoryx2::prelude::{IceoryxSend, ZeroCopySend, ipc};
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::service_name::ServiceName;

use crate::{CameraId, Features, HeadPose, Programme, PtzCommand, Tracks};

/// What can go wrong while opening a topic or one of its ports.
#[derive(Debug, thiserror::Error)]
pub enum TopicError {
    #[error("{name:?} is not a valid service name")]
    InvalidName { name: String },
    #[error("cannot open or create publish-subscribe service {name}: {source:?}")]
    PublishSubscribe {
        name: String,
        source: PublishSubscribeOpenOrCreateError,
    },
    #[error("cannot open or create event service {name}: {source:?}")]
    Event {
        name: String,
        source: EventOpenOrCreateError,
    },
    #[error("cannot create a publisher on {name}: {source:?}")]
    Publisher {
        name: String,
        source: PublisherCreateError,
    },
    #[error("cannot create a subscriber on {name}: {source:?}")]
    Subscriber {
        name: String,
        source: SubscriberCreateError,
    },
    #[error("cannot create a notifier on {name}: {source:?}")]
    Notifier {
        name: String,
        source: NotifierCreateError,
    },
    #[error("cannot create a listener on {name}: {source:?}")]
    Listener {
        name: String,
        source: ListenerCreateError,
    },
    #[error("cannot loan a {bytes} B sample on {name}: {source:?}")]
    Loan {
        name: String,
        bytes: usize,
        source: iceoryx2::port::LoanError,
    },
    #[error("cannot send on {name}: {source:?}")]
    Send { name: String, source: SendError },
    #[error("cannot notify on {name}: {source:?}")]
    Notify {
        name: String,
        source: NotifierNotifyError,
    },
    #[error("cannot receive on {name}: {source:?}")]
    Receive { name: String, source: ReceiveError },
}

/// Settings of one topic's publish-subscribe service, fixed by whoever creates it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TopicSettings {
    pub(crate) max_publishers: usize,
    pub(crate) max_subscribers: usize,
    /// Samples a subscriber holds before the oldest is overwritten.
    pub(crate) subscriber_buffer: usize,
    pub(crate) subscriber_max_borrowed: usize,
}

/// Features and commands are small and every one matters (a skipped flow sample is camera
/// motion lost), so subscribers buffer many: [`message_buffer`] of them, set from the
/// pipeline's frame rate and the longest stall it tolerates. The oldest still goes first when
/// a subscriber falls behind for longer, and the consumer counts it as overflowed.
fn small_settings() -> TopicSettings {
    TopicSettings {
        max_publishers: 2,
        max_subscribers: 8,
        subscriber_buffer: message_buffer(),
        subscriber_max_borrowed: 2,
    }
}

/// The fewest messages a subscriber buffers, whatever the configuration says.
pub const MIN_MESSAGE_BUFFER: usize = 64;
/// The most.
pub const MAX_MESSAGE_BUFFER: usize = 4096;

static MESSAGE_BUFFER: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(MIN_MESSAGE_BUFFER);

/// Sets how many messages a subscriber of a features, commands, pose or tracks topic buffers
/// (clamped to [`MIN_MESSAGE_BUFFER`]..=[`MAX_MESSAGE_BUFFER`]). Every process of a pipeline
/// sets the same value, from its configuration, before it opens a topic.
pub fn set_message_buffer(depth: usize) {
    MESSAGE_BUFFER.store(
        depth.clamp(MIN_MESSAGE_BUFFER, MAX_MESSAGE_BUFFER),
        std::sync::atomic::Ordering::Relaxed,
    );
}

/// How many messages a subscriber of a small topic buffers.
pub fn message_buffer() -> usize {
    MESSAGE_BUFFER.load(std::sync::atomic::Ordering::Relaxed)
}

/// One publish-subscribe service and its wake-up event service.
#[derive(Debug)]
pub struct Topic<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> {
    pub(crate) name: String,
    pub(crate) pubsub: PubSubFactory<ipc::Service, P, H>,
    pub(crate) event: EventFactory<ipc::Service>,
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName, TopicError> {
    ServiceName::new(name).map_err(|_| TopicError::InvalidName {
        name: name.to_owned(),
    })
}

pub(crate) fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<EventFactory<ipc::Service>, TopicError> {
    open_event_with(node, name, 16)
}

fn open_event_with(
    node: &Node<ipc::Service>,
    name: &str,
    max_listeners: usize,
) -> Result<EventFactory<ipc::Service>, TopicError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(8)
        .max_listeners(max_listeners)
        .open_or_create()
        .map_err(|source| TopicError::Event {
            name: name.to_owned(),
            source,
        })
}

/// Service name of a camera's vision features.
pub fn features_service_name(camera: &CameraId) -> String {
    format!("pitchcam/{camera}/features")
}

/// Service name of a camera's PTZ commands.
pub fn commands_service_name(camera: &CameraId) -> String {
    format!("pitchcam/{camera}/commands")
}

/// Service name of a PTZ head's reported pose.
pub fn pose_service_name(camera: &CameraId) -> String {
    format!("pitchcam/{camera}/pose")
}

/// Service name of a camera's player tracks.
pub fn tracks_service_name(camera: &CameraId) -> String {
    format!("pitchcam/{camera}/tracks")
}

fn small_topic<P: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: String,
) -> Result<Topic<P, ()>, TopicError> {
    small_topic_with(node, name, small_settings())
}

fn small_topic_with<P: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: String,
    s: TopicSettings,
) -> Result<Topic<P, ()>, TopicError> {
    let pubsub = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<P>()
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .subscriber_max_buffer_size(s.subscriber_buffer)
        .subscriber_max_borrowed_samples(s.subscriber_max_borrowed)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|source| TopicError::PublishSubscribe {
            name: name.clone(),
            source,
        })?;
    // A listener a subscriber: as many as it may have.
    let event = open_event_with(node, &name, s.max_subscribers.max(16))?;
    Ok(Topic {
        name,
        pubsub,
        event,
    })
}

/// Opens a small topic as the process that made it made it, or `None` while it (or its
/// wake-up event) does not exist yet: for an observer of a pipeline that does not know its
/// frame rate, and so the buffer its topics were made with (the director). Made by such an
/// observer, a topic would have the fewest buffered messages, and a faster pipeline asking
/// for more could not open it.
fn open_made_small_topic<P: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: String,
) -> Result<Option<Topic<P, ()>>, TopicError> {
    use iceoryx2::service::builder::event::EventOpenError;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
    let pubsub = match node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<P>()
        .open()
    {
        Ok(p) => p,
        Err(PublishSubscribeOpenError::DoesNotExist) => return Ok(None),
        Err(e) => {
            return Err(TopicError::PublishSubscribe {
                name,
                source: PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e),
            });
        }
    };
    let event = match node.service_builder(&service_name(&name)?).event().open() {
        Ok(e) => e,
        Err(EventOpenError::DoesNotExist) => return Ok(None),
        Err(e) => {
            return Err(TopicError::Event {
                name,
                source: EventOpenOrCreateError::EventOpenError(e),
            });
        }
    };
    Ok(Some(Topic {
        name,
        pubsub,
        event,
    }))
}

/// A camera's features topic as its pipeline made it, `None` until it has
/// (`open_made_small_topic`).
pub fn open_made_features_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Option<Topic<Features, ()>>, TopicError> {
    open_made_small_topic(node, features_service_name(camera))
}

/// A camera head's pose topic as its pipeline made it, `None` until it has.
pub fn open_made_pose_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Option<Topic<HeadPose, ()>>, TopicError> {
    open_made_small_topic(node, pose_service_name(camera))
}

/// A camera's tracks topic as its pipeline made it, `None` until it has.
pub fn open_made_tracks_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Option<Topic<Tracks, ()>>, TopicError> {
    open_made_small_topic(node, tracks_service_name(camera))
}

/// Opens (or creates) the topic a camera's vision features travel on.
pub fn features_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Topic<Features, ()>, TopicError> {
    small_topic(node, features_service_name(camera))
}

/// Opens (or creates) the topic a camera's PTZ commands travel on.
pub fn commands_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Topic<PtzCommand, ()>, TopicError> {
    small_topic(node, commands_service_name(camera))
}

/// Opens (or creates) the topic a camera's player tracks travel on.
pub fn tracks_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Topic<Tracks, ()>, TopicError> {
    small_topic(node, tracks_service_name(camera))
}

/// Opens (or creates) the topic a PTZ head reports its pose on.
pub fn pose_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Topic<HeadPose, ()>, TopicError> {
    small_topic(node, pose_service_name(camera))
}

/// Service name of the programme: the director's choice of camera, one for the production.
pub const PROGRAMME_SERVICE_NAME: &str = "pitchcam/programme";

/// Opens (or creates) the topic the director publishes the programme on. It is shared by
/// every pipeline of a production, each of which may set its own [`message_buffer`]: its
/// settings are fixed instead (whoever creates it, every other opens it), and a subscriber
/// that falls behind loses the oldest programmes, the newest being what counts.
pub fn programme_topic(node: &Node<ipc::Service>) -> Result<Topic<Programme, ()>, TopicError> {
    small_topic_with(
        node,
        PROGRAMME_SERVICE_NAME.to_owned(),
        TopicSettings {
            max_publishers: 2,
            max_subscribers: 64,
            subscriber_buffer: MIN_MESSAGE_BUFFER,
            subscriber_max_borrowed: 2,
        },
    )
}

impl<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> Topic<P, H> {
    pub fn name(&self) -> &str {
        &self.name
    }

    pub(crate) fn notifier(&self) -> Result<Notifier<ipc::Service>, TopicError> {
        self.event
            .notifier_builder()
            .create()
            .map_err(|source| TopicError::Notifier {
                name: self.name.clone(),
                source,
            })
    }

    /// A subscriber and the listener that wakes it.
    pub fn subscriber(&self) -> Result<TopicSubscriber<P, H>, TopicError> {
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .create()
            .map_err(|source| TopicError::Subscriber {
                name: self.name.clone(),
                source,
            })?;
        let listener =
            self.event
                .listener_builder()
                .create()
                .map_err(|source| TopicError::Listener {
                    name: self.name.clone(),
                    source,
                })?;
        Ok(TopicSubscriber {
            name: self.name.clone(),
            subscriber,
            listener,
            #[cfg(feature = "opencv")]
            headers: Default::default(),
        })
    }
}

impl<P: Debug + ZeroCopySend + 'static> Topic<P, ()> {
    /// A publisher of small fixed-size messages.
    pub fn publisher(&self) -> Result<TopicPublisher<P, ()>, TopicError> {
        let publisher = self
            .pubsub
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|source| TopicError::Publisher {
                name: self.name.clone(),
                source,
            })?;
        Ok(TopicPublisher {
            name: self.name.clone(),
            publisher,
            notifier: self.notifier()?,
            #[cfg(feature = "opencv")]
            headers: Default::default(),
        })
    }
}

/// Sends samples and wakes the topic's listeners.
#[derive(Debug)]
pub struct TopicPublisher<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> {
    pub(crate) name: String,
    pub(crate) publisher: Publisher<ipc::Service, P, H>,
    pub(crate) notifier: Notifier<ipc::Service>,
    /// The `Mat` headers over the frames it loans (frame topics only).
    #[cfg(feature = "opencv")]
    pub(crate) headers: std::cell::RefCell<crate::frames::SlotHeaders>,
}

impl<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> TopicPublisher<P, H> {
    /// The port to loan samples from.
    pub fn port(&self) -> &Publisher<ipc::Service, P, H> {
        &self.publisher
    }

    /// Sends a sample written in place, then wakes the listeners. Returns how many
    /// subscribers it reached.
    pub fn send(&self, sample: SampleMut<ipc::Service, P, H>) -> Result<usize, TopicError> {
        let reached = sample.send().map_err(|source| TopicError::Send {
            name: self.name.clone(),
            source,
        })?;
        self.notifier
            .notify()
            .map_err(|source| TopicError::Notify {
                name: self.name.clone(),
                source,
            })?;
        Ok(reached)
    }
}

impl<P: Debug + ZeroCopySend + Copy + 'static> TopicPublisher<P, ()> {
    /// Sends a small message by value and wakes the listeners.
    pub fn send_value(&self, value: P) -> Result<usize, TopicError> {
        let reached = self
            .publisher
            .send_copy(value)
            .map_err(|source| TopicError::Send {
                name: self.name.clone(),
                source,
            })?;
        self.notifier
            .notify()
            .map_err(|source| TopicError::Notify {
                name: self.name.clone(),
                source,
            })?;
        Ok(reached)
    }
}

/// Receives samples; its listener is what a worker waits on.
#[derive(Debug)]
pub struct TopicSubscriber<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> {
    pub(crate) name: String,
    pub(crate) subscriber: Subscriber<ipc::Service, P, H>,
    pub(crate) listener: Listener<ipc::Service>,
    /// The `Mat` headers over the frames it receives (frame topics only).
    #[cfg(feature = "opencv")]
    pub(crate) headers: std::cell::RefCell<crate::frames::SlotHeaders>,
}

impl<P: IceoryxSend + Debug + ?Sized + 'static, H: Debug + ZeroCopySend> TopicSubscriber<P, H> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

impl<P: Debug + ZeroCopySend + Copy + 'static> TopicSubscriber<P, ()> {
    /// The next message waiting, oldest first.
    pub fn receive_value(&self) -> Result<Option<P>, TopicError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(|source| TopicError::Receive {
                name: self.name.clone(),
                source,
            })?
            .map(|s| *s.payload()))
    }
}
