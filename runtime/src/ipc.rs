//! iceoryx2 plumbing: a node with a per-run prefix, and typed ports.
//!
//! - [`IpcNode`]: an `ipc::Service` node whose every shared-memory file and
//!   socket is named with a per-run prefix (from `STILLWATER_IOX_PREFIX` or an
//!   explicit argument), so runs and tests never see each other.
//! - [`Output<T>`]: publisher + notifier on the service of the same name.
//! - [`Input<T>`]: subscriber + listener (none for a polled input:
//!   [`IpcNode::input_polled`]); [`Input::drain_valid`] returns the newest
//!   sample a check accepts and counts what the consumer did not act on;
//!   [`Input::wait_until`] waits for a notification to an absolute deadline
//!   with a high-resolution timer.
//!
//! Every service is created with the constants of
//! [`shared_types::services`]: history 0, safe overflow, the publisher and
//! subscriber limits, and a *service* maximum subscriber buffer of
//! [`RECORDER_SUBSCRIBER_BUFFER`] so that the recorder can open any service;
//! each [`Input`] then asks for its own buffer depth (the control path uses
//! [`CONTROL_SUBSCRIBER_BUFFER`]).
//!
//! The ports of an `ipc::Service` node are single-threaded (`!Send`): create
//! them in the thread that uses them.

use std::cell::Cell;
use std::fmt::Debug;

use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    ipc, set_log_level_from_env_or, CallbackProgression, Config, FileName, LogLevel, NodeName,
    PortFactory, SemanticString, ServiceName, ZeroCopySend,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared_types::services::{
    max_publishers, CONTROL_SUBSCRIBER_BUFFER, HISTORY_SIZE, MAX_LOANS, MAX_SUBSCRIBERS,
    RECORDER_SUBSCRIBER_BUFFER,
};
use shared_types::HasHeader;

/// The environment variable holding the per-run iceoryx2 prefix.
pub const PREFIX_ENV: &str = "STILLWATER_IOX_PREFIX";
/// The prefix used when neither an argument nor [`PREFIX_ENV`] gives one.
pub const DEFAULT_PREFIX: &str = "stillwater_";

/// What can go wrong with iceoryx2. Each variant names the service or port
/// concerned and carries iceoryx2's own error (its `Debug` form: iceoryx2's
/// error enums are plain and `Copy`).
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A prefix, node name or service name is not acceptable to iceoryx2.
    #[error("invalid {what} {value:?}: {reason}")]
    InvalidName {
        /// "prefix", "node name" or "service name".
        what: &'static str,
        /// The offending value.
        value: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The node could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {reason}")]
    Node {
        /// The node name.
        node: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A service could not be opened or created (often: it exists with
    /// incompatible settings or payload type).
    #[error("cannot open or create service {service:?}: {reason}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on {service:?}: {reason}")]
    Port {
        /// "publisher", "subscriber", "notifier" or "listener".
        port: &'static str,
        /// The service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Loaning a sample failed (all loans in use, or out of memory).
    #[error("loan on {service:?} failed: {source:?}")]
    Loan {
        /// The service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::LoanError,
    },
    /// Sending a sample failed.
    #[error("send on {service:?} failed: {source:?}")]
    Send {
        /// The service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::SendError,
    },
    /// The sample was sent, but the notification that wakes its subscribers failed.
    #[error("notify on {service:?} failed (the sample was sent): {source:?}")]
    Notify {
        /// The service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::notifier::NotifierNotifyError,
    },
    /// Receiving failed.
    #[error("receive on {service:?} failed: {source:?}")]
    Receive {
        /// The service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
    /// [`remove_run_leftovers`] found live nodes on the prefix.
    #[error("prefix {prefix:?} is still in use by {alive} live node(s)")]
    PrefixInUse {
        /// The prefix.
        prefix: String,
        /// Live nodes found.
        alive: usize,
    },
    /// Listing the nodes of a prefix or removing a leftover failed.
    #[error("cleanup of prefix {prefix:?} failed: {reason}")]
    Cleanup {
        /// The prefix.
        prefix: String,
        /// What failed.
        reason: String,
    },
    /// Draining the listener failed.
    #[error("listener wait on {service:?} failed: {reason}")]
    Listen {
        /// The service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Sets iceoryx2's own log level to `Warn`, or to the level in the
/// environment variable `IOX2_LOG_LEVEL` if set. Called by
/// [`IpcNode::new`]; idempotent.
///
/// Combined with the explicit [`Config`] that [`IpcNode`] passes (no config
/// file is searched), iceoryx2 prints nothing at start.
pub fn quiet_iceoryx2_logging() {
    set_log_level_from_env_or(LogLevel::Warn);
}

/// The prefix to use: `explicit` if given, else `$STILLWATER_IOX_PREFIX`,
/// else [`DEFAULT_PREFIX`].
pub fn resolve_prefix(explicit: Option<&str>) -> String {
    match explicit {
        Some(p) => p.to_string(),
        None => std::env::var(PREFIX_ENV).unwrap_or_else(|_| DEFAULT_PREFIX.to_string()),
    }
}

/// An iceoryx2 configuration with the default values and `prefix`.
pub fn config_with_prefix(prefix: &str) -> Result<Config, IpcError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| IpcError::InvalidName {
        what: "prefix",
        value: prefix.to_string(),
        reason: format!("{e:?}"),
    })?;
    // iceoryx2 keeps its node and service records under one root directory
    // (default /tmp/iceoryx2/, created mode 0750 by whoever ran first). A
    // user other than root gets a root of its own, so a stack run by a
    // service user never trips over the directories a root run left.
    let uid = nix::unistd::getuid();
    if !uid.is_root() {
        let root = format!("/tmp/iceoryx2-uid{uid}/");
        let path =
            iceoryx2::prelude::Path::new(root.as_bytes()).map_err(|e| IpcError::InvalidName {
                what: "root path",
                value: root.clone(),
                reason: format!("{e:?}"),
            })?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

/// A fresh publisher epoch: different after every restart (CLOCK_REALTIME
/// microseconds mixed with the pid), never 0.
pub fn new_epoch() -> u32 {
    let micros = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    let mixed = (micros ^ (micros >> 32) ^ u64::from(std::process::id()).rotate_left(16)) as u32;
    mixed.max(1)
}

/// What [`remove_run_leftovers`] removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Leftovers {
    /// Dead nodes whose stale resources were removed.
    pub dead_nodes: usize,
    /// Files of the prefix removed from `/dev/shm` (the global management
    /// segment).
    pub files: usize,
}

/// Removes what a finished run leaves behind on `prefix`: the stale
/// resources of dead nodes, and iceoryx2's per-prefix *global management
/// segment* (`/dev/shm/<prefix>…node.<version>.global_mgmt`, a node counter
/// that iceoryx2 0.10 creates persistent and never removes by itself).
///
/// Refuses with [`IpcError::PrefixInUse`] while any node of the prefix is
/// alive: only the supervisor at the end of a run, or a test after dropping
/// its nodes, should call this.
pub fn remove_run_leftovers(prefix: &str) -> Result<Leftovers, IpcError> {
    let config = config_with_prefix(prefix)?;
    let mut alive = 0usize;
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Alive(_) | NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                alive += 1
            }
            NodeState::Dead(view) => dead.push(view),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Cleanup {
        prefix: prefix.to_string(),
        reason: format!("{e:?}"),
    })?;
    if alive > 0 {
        return Err(IpcError::PrefixInUse {
            prefix: prefix.to_string(),
            alive,
        });
    }
    let mut out = Leftovers::default();
    for view in dead {
        view.try_remove_stale_resources()
            .map_err(|e| IpcError::Cleanup {
                prefix: prefix.to_string(),
                reason: format!("{e:?}"),
            })?;
        out.dead_nodes += 1;
    }
    let rd = match std::fs::read_dir("/dev/shm") {
        Ok(rd) => rd,
        Err(_) => return Ok(out),
    };
    for entry in rd.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(prefix) && name.ends_with(".global_mgmt") {
            std::fs::remove_file(entry.path()).map_err(|e| IpcError::Cleanup {
                prefix: prefix.to_string(),
                reason: format!("{}: {e}", name),
            })?;
            out.files += 1;
        }
    }
    Ok(out)
}

/// Removes the stale resources of the dead nodes of `prefix` (all of them,
/// or only the node named `only`), leaving live nodes alone: what the
/// supervisor does before it restarts a process that was killed, so that the
/// new one finds free publisher and subscriber slots. Returns the number of
/// dead nodes cleaned. iceoryx2's cleanup may panic on a torn resource
/// (cf. iceoryx2 #1880): that is caught and reported as
/// [`IpcError::Cleanup`].
pub fn remove_dead_nodes(prefix: &str, only: Option<&str>) -> Result<usize, IpcError> {
    let cleanup_err = |reason: String| IpcError::Cleanup {
        prefix: prefix.to_string(),
        reason,
    };
    let config = config_with_prefix(prefix)?;
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut dead = Vec::new();
        Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Dead(view) = state {
                let name_matches = match only {
                    None => true,
                    Some(n) => {
                        use iceoryx2::node::NodeView;
                        view.details()
                            .as_ref()
                            .is_some_and(|d| d.name().as_str() == n)
                    }
                };
                if name_matches {
                    dead.push(view);
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| format!("{e:?}"))?;
        let mut n = 0usize;
        for view in dead {
            view.blocking_remove_stale_resources(std::time::Duration::from_millis(200))
                .map_err(|e| format!("{e:?}"))?;
            n += 1;
        }
        Ok::<usize, String>(n)
    }));
    match r {
        Ok(Ok(n)) => Ok(n),
        Ok(Err(reason)) => Err(cleanup_err(reason)),
        Err(_) => Err(cleanup_err("iceoryx2 panicked during the cleanup".into())),
    }
}

/// An iceoryx2 node of this process.
pub struct IpcNode {
    node: Node<ipc::Service>,
    prefix: String,
}

impl Debug for IpcNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpcNode")
            .field("name", &self.node.name().as_str())
            .field("prefix", &self.prefix)
            .finish()
    }
}

impl IpcNode {
    /// Creates node `name` with the prefix from [`resolve_prefix`] (`prefix`,
    /// else `$STILLWATER_IOX_PREFIX`, else [`DEFAULT_PREFIX`]). Quietens
    /// iceoryx2's logging and installs the SIGINT/SIGTERM capture.
    ///
    /// Creating a node also removes the resources of dead nodes of the same
    /// prefix (iceoryx2's `cleanup_dead_nodes_on_creation`).
    pub fn new(name: &str, prefix: Option<&str>) -> Result<Self, IpcError> {
        quiet_iceoryx2_logging();
        crate::shutdown::install();
        let prefix = resolve_prefix(prefix);
        let config = config_with_prefix(&prefix)?;
        let node_name = NodeName::new(name).map_err(|e| IpcError::InvalidName {
            what: "node name",
            value: name.to_string(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::Node {
                node: name.to_string(),
                reason: format!("{e:?}"),
            })?;
        Ok(IpcNode { node, prefix })
    }

    /// The iceoryx2 node, for anything the wrappers do not cover.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The prefix in use.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Creates an [`Output`] on `service` (a `shared_types::services` name).
    pub fn output<T>(&self, service: &'static str) -> Result<Output<T>, IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        let (name, pubsub) = self.pubsub_service::<T>(service)?;
        let publisher = pubsub
            .publisher_builder()
            .max_loaned_samples(MAX_LOANS)
            .create()
            .map_err(|e| port_err("publisher", service, e))?;
        let event = self.event_service(service, &name)?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| port_err("notifier", service, e))?;
        Ok(Output {
            service,
            publisher,
            notifier,
            pubsub,
            event,
            epoch: new_epoch(),
            next_seq: 0,
            sent: 0,
            notify_failures: 0,
        })
    }

    /// Creates an [`Input`] on `service` with the control-path buffer depth
    /// ([`CONTROL_SUBSCRIBER_BUFFER`]).
    pub fn input<T>(&self, service: &'static str) -> Result<Input<T>, IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        self.input_with_buffer(service, CONTROL_SUBSCRIBER_BUFFER)
    }

    /// Creates an [`Input`] on `service` keeping up to `buffer` unread
    /// samples (at most [`RECORDER_SUBSCRIBER_BUFFER`]); older ones are
    /// overwritten and counted as lost.
    pub fn input_with_buffer<T>(
        &self,
        service: &'static str,
        buffer: usize,
    ) -> Result<Input<T>, IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        self.make_input(service, buffer, true)
    }

    /// Creates an [`Input`] without a listener, for a consumer that drains
    /// on its own schedule (the recorder, the supervisor): publishers then
    /// never spend a notification on it, which on the control path is one
    /// `sendto(2)` per listener and sample. `buffer` as for
    /// [`Self::input_with_buffer`]. It cannot be waited on.
    pub fn input_polled<T>(
        &self,
        service: &'static str,
        buffer: usize,
    ) -> Result<Input<T>, IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        self.make_input(service, buffer, false)
    }

    fn make_input<T>(
        &self,
        service: &'static str,
        buffer: usize,
        listen: bool,
    ) -> Result<Input<T>, IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        let (name, pubsub) = self.pubsub_service::<T>(service)?;
        let buffer = buffer.clamp(1, RECORDER_SUBSCRIBER_BUFFER);
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| port_err("subscriber", service, e))?;
        let event = self.event_service(service, &name)?;
        let listener = if listen {
            let l = event
                .listener_builder()
                .create()
                .map_err(|e| port_err("listener", service, e))?;
            Some(l)
        } else {
            None
        };
        Ok(Input {
            service,
            subscriber,
            listener,
            pubsub,
            event,
            max_per_drain: 4 * buffer,
            last: Cell::new(None),
            counters: Cell::new(InputCounters::default()),
        })
    }

    /// The publish-subscribe service `service` with the limits every
    /// opener must ask for (`shared_types::services`).
    fn pubsub_service<T>(
        &self,
        service: &'static str,
    ) -> Result<(ServiceName, PubSubFactory<ipc::Service, T, ()>), IpcError>
    where
        T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    {
        let name = service_name(service)?;
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(HISTORY_SIZE)
            .subscriber_max_buffer_size(RECORDER_SUBSCRIBER_BUFFER)
            .enable_safe_overflow(true)
            .max_publishers(max_publishers(service))
            .max_subscribers(MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| service_err(service, e))?;
        Ok((name, pubsub))
    }

    fn event_service(
        &self,
        service: &'static str,
        name: &ServiceName,
    ) -> Result<EventFactory<ipc::Service>, IpcError> {
        self.node
            .service_builder(name)
            .event()
            .max_notifiers(max_publishers(service))
            .max_listeners(MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| service_err(service, e))
    }
}

fn service_name(service: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(service).map_err(|e| IpcError::InvalidName {
        what: "service name",
        value: service.to_string(),
        reason: format!("{e:?}"),
    })
}

fn service_err(service: &str, e: impl Debug) -> IpcError {
    IpcError::Service {
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

fn port_err(port: &'static str, service: &'static str, e: impl Debug) -> IpcError {
    IpcError::Port {
        port,
        service,
        reason: format!("{e:?}"),
    }
}

/// The sending side of a service: publisher plus notifier.
pub struct Output<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    service: &'static str,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    pubsub: PubSubFactory<ipc::Service, T, ()>,
    event: EventFactory<ipc::Service>,
    epoch: u32,
    next_seq: u64,
    sent: u64,
    notify_failures: u64,
}

impl<T> Debug for Output<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Output")
            .field("service", &self.service)
            .field("epoch", &self.epoch)
            .field("sent", &self.sent)
            .field("notify_failures", &self.notify_failures)
            .finish()
    }
}

impl<T> Output<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    /// Publishes `value` as it is (loan, write, send), then notifies the
    /// listeners. Never blocks (safe overflow), never allocates.
    ///
    /// On [`IpcError::Notify`] the sample *was* delivered; subscribers
    /// waiting in a WaitSet wake at the next notification or deadline.
    pub fn publish(&mut self, value: T) -> Result<(), IpcError> {
        let service = self.service;
        // iceoryx2 0.10 allocates one small `Rc` per loan: counted apart.
        let sample = crate::alloc_count::in_iceoryx2_loan(|| self.publisher.loan_uninit())
            .map_err(|source| IpcError::Loan { service, source })?;
        sample
            .write_payload(value)
            .send()
            .map_err(|source| IpcError::Send { service, source })?;
        self.sent += 1;
        self.next_seq = value.header().seq.wrapping_add(1).max(self.next_seq);
        match self.notifier.notify() {
            Ok(_) => Ok(()),
            Err(source) => {
                self.notify_failures += 1;
                Err(IpcError::Notify { service, source })
            }
        }
    }

    /// Sets the header's `seq` (this output's own counter), `epoch` (this
    /// output's, new at every start) and `stamp_ns`, then [`Self::publish`]es.
    /// `origin_ns`, `cycle` and `flags` are left as the stage set them.
    pub fn publish_stamped(&mut self, mut value: T, stamp_ns: u64) -> Result<(), IpcError> {
        let h = value.header_mut();
        h.seq = self.next_seq;
        h.epoch = self.epoch;
        h.stamp_ns = stamp_ns;
        self.publish(value)
    }

    /// The epoch [`Self::publish_stamped`] writes.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// Sets the epoch [`Self::publish_stamped`] writes (the `--epoch` the
    /// supervisor gave this start; 0 is replaced by a fresh [`new_epoch`]).
    pub fn set_epoch(&mut self, epoch: u32) {
        self.epoch = if epoch == 0 { new_epoch() } else { epoch };
    }

    /// The subscribers connected to this service now (every process's, this
    /// one's excluded as it has none), read from the service's shared state.
    pub fn number_of_subscribers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }

    /// The listeners of this service's event now: subscribers that can be woken.
    pub fn number_of_listeners(&self) -> usize {
        self.event.dynamic_config().number_of_listeners()
    }

    /// The sequence number the next [`Self::publish_stamped`] writes.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Samples sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Notifications that failed so far (their samples were sent).
    pub fn notify_failures(&self) -> u64 {
        self.notify_failures
    }

    /// The service name.
    pub fn service(&self) -> &'static str {
        self.service
    }
}

/// How [`Input::wait_until`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// A notification is pending.
    Notified,
    /// The deadline passed first.
    Deadline,
    /// A signal interrupted the wait: check for shutdown, then wait again.
    Interrupted,
    /// `ppoll` failed with this errno (do not retry in a loop).
    Failed(i32),
}

/// How [`Input::serve_until`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// The drain reported that it got what it waited for.
    Done,
    /// The deadline came first.
    Deadline,
    /// Shutdown was requested.
    Shutdown,
    /// `ppoll` failed with this errno; the call slept to the deadline
    /// instead of spinning on it.
    WaitFailed(i32),
}

/// What an [`Input`] has seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct InputCounters {
    /// Samples received from the subscriber buffer.
    pub received: u64,
    /// Samples received but superseded by a newer one in the same drain: the
    /// consumer was slower than the publisher.
    pub skipped: u64,
    /// Samples never received: gaps in `header.seq` within one epoch (the
    /// buffer overflowed and the oldest were overwritten).
    pub overwritten: u64,
    /// Samples whose `seq` did not increase within the epoch.
    pub out_of_order: u64,
    /// Changes of the publisher epoch (publisher restarts).
    pub epoch_changes: u64,
    /// Drains that found nothing.
    pub empty_drains: u64,
}

impl InputCounters {
    /// Samples published that the consumer did not act on: skipped plus
    /// overwritten.
    pub fn lost(&self) -> u64 {
        self.skipped + self.overwritten
    }
}

/// The receiving side of a service: subscriber plus listener.
///
/// All methods take `&self` (the counters are in `Cell`s) so that an `Input`
/// can be attached to a WaitSet and drained from its callback at once.
pub struct Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    service: &'static str,
    subscriber: Subscriber<ipc::Service, T, ()>,
    /// None for a polled input ([`IpcNode::input_polled`]).
    listener: Option<Listener<ipc::Service>>,
    pubsub: PubSubFactory<ipc::Service, T, ()>,
    event: EventFactory<ipc::Service>,
    max_per_drain: usize,
    last: Cell<Option<(u32, u64)>>,
    counters: Cell<InputCounters>,
}

impl<T> Debug for Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Input")
            .field("service", &self.service)
            .field("counters", &self.counters.get())
            .finish()
    }
}

impl<T> Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    /// Drains the listener's pending events and receives every queued
    /// sample; returns the newest (`None` if there was none). Samples
    /// superseded within this drain are counted as skipped, gaps in the
    /// sequence numbers as overwritten. Never blocks, never allocates.
    ///
    /// At most four buffer depths of samples are taken per call, so a
    /// publisher flooding the service cannot hold the consumer here; what is
    /// left is taken at the next call.
    pub fn drain_latest(&self) -> Result<Option<T>, IpcError> {
        self.drain_valid(|_| true)
    }

    /// Like [`Self::drain_latest`], but every queued sample, oldest first,
    /// goes through `check` and the newest one it accepts is returned: a
    /// rejected sample (a foreign or broken publisher's) neither hides the
    /// valid ones queued before it nor enters the port's counters (sequence
    /// gaps and epochs are accounted over accepted samples only); the
    /// caller counts what it rejects. Accepted samples superseded within the
    /// drain are counted as skipped. Never blocks, never allocates.
    pub fn drain_valid(&self, mut check: impl FnMut(&T) -> bool) -> Result<Option<T>, IpcError> {
        let mut newest: Option<T> = None;
        let mut accepted = 0u64;
        self.drain_with(|c, value| {
            if !check(&value) {
                return;
            }
            accepted += 1;
            self.account(c, value.header().epoch, value.header().seq);
            newest = Some(value);
        })?;
        if accepted > 1 {
            let mut c = self.counters.get();
            c.skipped += accepted - 1;
            self.counters.set(c);
        }
        Ok(newest)
    }

    /// Drains the listener's pending events and hands *every* queued sample,
    /// oldest first, to `f` (for a consumer that needs them all, like the
    /// recorder; nothing is counted as skipped). `f` returns whether it took
    /// the sample; sequence gaps are counted as overwritten over taken
    /// samples only. Returns the number of samples received, at most four
    /// buffer depths per call (the rest is taken at the next call). Never
    /// blocks, never allocates.
    pub fn drain_each(&self, mut f: impl FnMut(T) -> bool) -> Result<usize, IpcError> {
        self.drain_with(|c, value| {
            let (epoch, seq) = (value.header().epoch, value.header().seq);
            if f(value) {
                self.account(c, epoch, seq);
            }
        })
    }

    /// Receives at most four buffer depths of samples, each handed to `f`
    /// with the counters; counts received samples and empty drains.
    fn drain_with(&self, mut f: impl FnMut(&mut InputCounters, T)) -> Result<usize, IpcError> {
        self.consume_events()?;
        let mut c = self.counters.get();
        let mut taken = 0usize;
        while taken < self.max_per_drain {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(source) => {
                    self.counters.set(c);
                    return Err(IpcError::Receive {
                        service: self.service,
                        source,
                    });
                }
            };
            let value = *sample.payload();
            drop(sample);
            taken += 1;
            c.received += 1;
            f(&mut c, value);
        }
        if taken == 0 {
            c.empty_drains += 1;
        }
        self.counters.set(c);
        Ok(taken)
    }

    fn account(&self, c: &mut InputCounters, epoch: u32, seq: u64) {
        match self.last.get() {
            Some((e, s)) if e == epoch => {
                if seq > s {
                    c.overwritten += seq - s - 1;
                    self.last.set(Some((epoch, seq)));
                } else {
                    c.out_of_order += 1;
                }
            }
            Some(_) => {
                c.epoch_changes += 1;
                self.last.set(Some((epoch, seq)));
            }
            None => self.last.set(Some((epoch, seq))),
        }
    }

    /// Consumes the listener's pending events without receiving samples.
    /// A WaitSet wakes again at once for a listener whose events are left
    /// unconsumed (a busy loop), so [`crate::cycle::run_loop`] calls this on
    /// every wake of this input before calling back.
    pub fn consume_events(&self) -> Result<(), IpcError> {
        let Some(listener) = &self.listener else {
            return Ok(());
        };
        listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| IpcError::Listen {
                service: self.service,
                reason: format!("{e:?}"),
            })
    }

    /// The counters so far.
    pub fn counters(&self) -> InputCounters {
        self.counters.get()
    }

    /// The service name.
    pub fn service(&self) -> &'static str {
        self.service
    }

    /// The listener, to attach to a WaitSet of one's own (None for a polled
    /// input).
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Calls `drain` at once and after every notification until it returns
    /// true (it drains this input and says whether it got what it waits
    /// for), CLOCK_MONOTONIC reaches `deadline_ns`, or shutdown is
    /// requested; waits with [`Self::wait_until`] in between. The clock's
    /// wait for its command: never busy, never late by a jiffy.
    pub fn serve_until(&self, deadline_ns: u64, mut drain: impl FnMut() -> bool) -> Served {
        loop {
            if drain() {
                return Served::Done;
            }
            if crate::shutdown::shutdown_requested() {
                return Served::Shutdown;
            }
            match self.wait_until(deadline_ns) {
                Waited::Notified | Waited::Interrupted => {}
                Waited::Deadline => return Served::Deadline,
                Waited::Failed(errno) => {
                    crate::clock::sleep_until_ns(deadline_ns);
                    return Served::WaitFailed(errno);
                }
            }
        }
    }

    /// Blocks until a notification is pending on this input or
    /// CLOCK_MONOTONIC reaches `deadline_ns`, whichever is first, to the
    /// resolution of a high-resolution timer. Consumes nothing: drain next.
    ///
    /// iceoryx2 0.10's own timed waits are coarse: `Listener::timed_wait`
    /// sets `SO_RCVTIMEO`, which the kernel rounds up to whole jiffies (4 ms
    /// at HZ 250), and the WaitSet rounds up to whole milliseconds. The
    /// clock of the stack cannot wait like that for a command that may not
    /// come, so this waits with `ppoll(2)` on the listener's socket.
    #[allow(unsafe_code)]
    pub fn wait_until(&self, deadline_ns: u64) -> Waited {
        use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
        let now = crate::clock::monotonic_ns();
        if now >= deadline_ns {
            return Waited::Deadline;
        }
        let Some(listener) = &self.listener else {
            // Nothing can notify a polled input: just the deadline.
            return match crate::clock::sleep_until_ns(deadline_ns) {
                crate::clock::Wake::Interrupted => Waited::Interrupted,
                _ => Waited::Deadline,
            };
        };
        let left = deadline_ns - now;
        // SAFETY: the descriptor is the listener's own and lives as long as
        // `self`; it is only polled, never closed or read here.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        match r {
            n if n > 0 => Waited::Notified,
            0 => Waited::Deadline,
            _ => match std::io::Error::last_os_error().raw_os_error() {
                Some(libc::EINTR) => Waited::Interrupted,
                e => Waited::Failed(e.unwrap_or(0)),
            },
        }
    }

    /// The publishers connected to this service now, read from the
    /// service's shared state.
    pub fn number_of_publishers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_publishers()
    }

    /// The notifiers of this service's event now: publishers that can wake us.
    pub fn number_of_notifiers(&self) -> usize {
        self.event.dynamic_config().number_of_notifiers()
    }
}

/// Anything [`crate::cycle::run_loop`] can wait on: an [`Input`] of any
/// payload type.
pub trait Wakeable {
    /// The listener to attach (None: a polled input, which cannot be
    /// waited on).
    fn wake_listener(&self) -> Option<&Listener<ipc::Service>>;
    /// Consume the pending events of that listener.
    fn consume_wake_events(&self) -> Result<(), IpcError>;
    /// The service name, for messages.
    fn wake_service(&self) -> &'static str;
}

impl<T> Wakeable for Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn wake_listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }
    fn consume_wake_events(&self) -> Result<(), IpcError> {
        self.consume_events()
    }
    fn wake_service(&self) -> &'static str {
        self.service
    }
}
