//! iceoryx2 plumbing: a node with a per-run prefix, and typed ports.
//!
//! - [`IpcNode`]: a [`Transport`] node (iceoryx2's `ipc::Service` with a
//!   shared-memory semaphore as its event) whose every shared-memory file is
//!   named with a per-run prefix (from `STILLWATER_IOX_PREFIX` or an
//!   explicit argument), so runs and tests never see each other.
//! - [`Output<T>`]: publisher on the service, notifier on its event
//!   service (`shared_types::services::wake_service`: the service of the
//!   same name, but for the standby's commands).
//! - [`Input<T>`]: subscriber + listener (none for a polled input:
//!   [`IpcNode::input_polled`]); [`Input::drain_valid`] returns the newest
//!   sample a check accepts and counts what the consumer did not act on;
//!   [`Input::wait_until`] waits for a notification to an absolute deadline
//!   (`sem_wait` bounded by the thread's [`alarm`]).
//!
//! Every service is created with the constants of
//! [`shared_types::services`]: history 0, safe overflow, the publisher and
//! subscriber limits, and a *service* maximum subscriber buffer of
//! [`RECORDER_SUBSCRIBER_BUFFER`] so that the recorder can open any service;
//! each [`Input`] then asks for its own buffer depth (the control path uses
//! [`CONTROL_SUBSCRIBER_BUFFER`]).
//!
//! The ports of an `Transport` node are single-threaded (`!Send`): create
//! them in the thread that uses them.
//!
//! The node, the prefix and the service settings are here; the ports, their
//! counters, the errors and the cleanup of a prefix are in submodules whose
//! items are re-exported here.

use std::fmt::Debug;

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::{
    set_log_level_from_env_or, Config, FileName, LogLevel, NodeName, SemanticString, ServiceName,
    ZeroCopySend,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared_types::services::{
    max_notifiers, max_publishers, wake_service, CONTROL_SUBSCRIBER_BUFFER, EVENT_ID_MAX,
    HISTORY_SIZE, MAX_LOANS, MAX_SUBSCRIBERS, RECORDER_SUBSCRIBER_BUFFER,
};
use shared_types::HasHeader;

pub mod alarm;
mod cleanup;
mod counters;
mod error;
mod input;
mod output;
mod transport;

pub use cleanup::{remove_dead_nodes, remove_run_leftovers, Leftovers};
pub use counters::InputCounters;
pub use error::IpcError;
pub use input::{serve_on_until, wait_on_until, Input, Served, Waited, Wakeable};
pub use output::Output;
pub use transport::Transport;

/// The environment variable holding the per-run iceoryx2 prefix.
pub const PREFIX_ENV: &str = "STILLWATER_IOX_PREFIX";
/// The prefix used when neither an argument nor [`PREFIX_ENV`] gives one.
pub const DEFAULT_PREFIX: &str = "stillwater_";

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

/// An iceoryx2 node of this process.
pub struct IpcNode {
    node: Node<Transport>,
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
            .create::<Transport>()
            .map_err(|e| IpcError::Node {
                node: name.to_string(),
                reason: format!("{e:?}"),
            })?;
        Ok(IpcNode { node, prefix })
    }

    /// The iceoryx2 node, for anything the wrappers do not cover.
    pub fn node(&self) -> &Node<Transport> {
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
        let pubsub = self.pubsub_service::<T>(service)?;
        let publisher = pubsub
            .publisher_builder()
            .max_loaned_samples(MAX_LOANS)
            .create()
            .map_err(|e| port_err("publisher", service, e))?;
        let event = self.event_service(wake_service(service))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| port_err("notifier", service, e))?;
        Ok(Output::new(service, publisher, notifier, pubsub, event))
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
    /// `sem_post` per listener and sample. `buffer` as for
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
        let pubsub = self.pubsub_service::<T>(service)?;
        let buffer = buffer.clamp(1, RECORDER_SUBSCRIBER_BUFFER);
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| port_err("subscriber", service, e))?;
        let event = self.event_service(wake_service(service))?;
        let listener = if listen {
            let l = event
                .listener_builder()
                .create()
                .map_err(|e| port_err("listener", service, e))?;
            Some(l)
        } else {
            None
        };
        Ok(Input::new(
            service, subscriber, listener, pubsub, event, buffer,
        ))
    }

    /// The publish-subscribe service `service` with the limits every
    /// opener must ask for (`shared_types::services`).
    fn pubsub_service<T>(
        &self,
        service: &'static str,
    ) -> Result<PubSubFactory<Transport, T, ()>, IpcError>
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
        Ok(pubsub)
    }

    /// The event service `event` (a [`wake_service`]).
    fn event_service(&self, event: &'static str) -> Result<EventFactory<Transport>, IpcError> {
        let name = service_name(event)?;
        self.node
            .service_builder(&name)
            .event()
            .event_id_max_value(EVENT_ID_MAX)
            .max_notifiers(max_notifiers(event))
            .max_listeners(MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| service_err(event, e))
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
