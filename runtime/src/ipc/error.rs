//! [`IpcError`]: everything that can go wrong with iceoryx2, each variant
//! naming the service or port concerned.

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
    /// [`remove_run_leftovers`](super::remove_run_leftovers) found live nodes on the prefix.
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
