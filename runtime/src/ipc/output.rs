//! [`Output`]: the sending side of a service, publisher plus notifier,
//! which stamps the header's sequence number and epoch.

use std::fmt::Debug;
use std::mem::MaybeUninit;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{PortFactory, ZeroCopySend};
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared_types::services::wake_only_flagged;
use shared_types::{Flags, HasHeader};

use super::{new_epoch, IpcError, Transport};

/// The sending side of a service: publisher plus notifier.
pub struct Output<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    service: &'static str,
    /// A sample loaned ahead of its publish ([`Self::preloan`]); declared
    /// before the publisher, so that it is returned first when dropped.
    loaned: Option<SampleMutUninit<Transport, MaybeUninit<T>, ()>>,
    publisher: Publisher<Transport, T, ()>,
    notifier: Notifier<Transport>,
    pubsub: PubSubFactory<Transport, T, ()>,
    event: EventFactory<Transport>,
    epoch: u32,
    next_seq: u64,
    sent: u64,
    /// Of `sent`, the samples loaned ahead ([`Self::preloan`]).
    sent_preloaned: u64,
    notify_failures: u64,
    /// A publish notifies only samples with one of these header flags
    /// ([`wake_only_flagged`]); `None`: every publish notifies.
    wake_only: Option<Flags>,
    unnotified: u64,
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
            .field("unnotified", &self.unnotified)
            .finish()
    }
}

impl<T> Output<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    /// The port of `service` over its created publisher and notifier, with a
    /// fresh epoch and nothing sent yet ([`super::IpcNode::output`]).
    pub(super) fn new(
        service: &'static str,
        publisher: Publisher<Transport, T, ()>,
        notifier: Notifier<Transport>,
        pubsub: PubSubFactory<Transport, T, ()>,
        event: EventFactory<Transport>,
    ) -> Self {
        Output {
            service,
            loaned: None,
            publisher,
            notifier,
            pubsub,
            event,
            epoch: new_epoch(),
            next_seq: 0,
            sent: 0,
            sent_preloaned: 0,
            notify_failures: 0,
            wake_only: wake_only_flagged(service),
            unnotified: 0,
        }
    }

    /// Publishes `value` as it is (loan, write, send), then notifies the
    /// listeners, unless the service wakes them only for flagged samples
    /// ([`wake_only_flagged`]) and `value` carries none of those flags.
    /// The sample is the one [`Self::preloan`] loaned, if it did, or is
    /// loaned now. Never blocks (safe overflow), never allocates.
    ///
    /// On [`IpcError::Notify`] the sample *was* delivered; subscribers
    /// waiting on it wake at the next notification or deadline.
    pub fn publish(&mut self, value: T) -> Result<(), IpcError> {
        let service = self.service;
        self.connect();
        let (sample, preloaned) = match self.loaned.take() {
            Some(s) => (s, true),
            None => (self.loan()?, false),
        };
        sample
            .write_payload(value)
            .send()
            .map_err(|source| IpcError::Send { service, source })?;
        self.sent += 1;
        self.sent_preloaned += u64::from(preloaned);
        self.next_seq = value.header().seq.wrapping_add(1).max(self.next_seq);
        if self
            .wake_only
            .is_some_and(|flags| value.header().flags & flags == 0)
        {
            self.unnotified += 1;
            return Ok(());
        }
        match self.notifier.notify() {
            Ok(_) => Ok(()),
            Err(source) => {
                self.notify_failures += 1;
                Err(IpcError::Notify { service, source })
            }
        }
    }

    /// Loans the sample the next [`Self::publish`] will send, unless one is
    /// loaned already: the loan's work (taking back the samples every
    /// subscriber has released, a chunk of the data segment, iceoryx2's
    /// bookkeeping of the sample) then happens here, off the path from the
    /// input to the publish. A stage calls it in the slack before its next
    /// input is due. A failure is left to the publish, which loans again.
    pub fn preloan(&mut self) {
        if self.loaned.is_none() {
            self.connect();
            self.loaned = self.loan().ok();
        }
    }

    /// A sample loaned ahead is held ([`Self::preloan`]).
    pub fn has_preloaned(&self) -> bool {
        self.loaned.is_some()
    }

    fn loan(&self) -> Result<SampleMutUninit<Transport, MaybeUninit<T>, ()>, IpcError> {
        // iceoryx2 0.10 allocates one small `Rc` per loan: counted apart.
        crate::alloc_count::in_iceoryx2_loan(|| self.publisher.loan_uninit()).map_err(|source| {
            IpcError::Loan {
                service: self.service,
                source,
            }
        })
    }

    /// Connects the publisher and the notifier to the subscribers and
    /// listeners that appeared since the last call (a started or restarted
    /// process's, a monitor's), which iceoryx2 would otherwise do inside the
    /// next send and notify; its allocations are counted as iceoryx2's
    /// connect ([`crate::alloc_count::in_iceoryx2_connect`]). Every publish
    /// calls it first. A failure is reported by the send that follows
    /// (which tries again).
    pub fn connect(&self) {
        crate::alloc_count::in_iceoryx2_connect(|| {
            let _ = self.publisher.update_connections();
            let _ = self.notifier.update_connections();
        });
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

    /// Of [`Self::sent`], the samples [`Self::preloan`] loaned ahead.
    pub fn sent_preloaned(&self) -> u64 {
        self.sent_preloaned
    }

    /// Samples sent without a notification so far ([`wake_only_flagged`]).
    pub fn unnotified(&self) -> u64 {
        self.unnotified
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
