//! The iceoryx2 service type every port of the stack uses.
//!
//! [`Transport`] is iceoryx2 0.10's `ipc::Service` with one concept
//! changed: its event (the notification that wakes a waiting port) is
//! iceoryx2-cal's `SemaphoreShmCountingBitSet`, a process-shared POSIX
//! semaphore in the event's shared memory, instead of `ipc::Service`'s unix
//! datagram socket (`UnixDatagramShmCountingBitSet`). Everything else, the
//! zero-copy data path included, is `ipc::Service`'s own.
//!
//! A notification is then a `sem_post` (one `futex` wake when the listener
//! sleeps) and a wait a `sem_wait`, where the socket costs a `sendto(2)`
//! (an allocated socket buffer, a poll wake-up) and a `ppoll` plus two
//! `recvfrom(2)` per hop. `docs/BENCHMARKS.md` has the figures.
//!
//! The price: a semaphore has no file descriptor, so a listener of this
//! service can neither be polled nor attached to a WaitSet. Ports are
//! waited on one at a time with [`crate::ipc::wait_on_until`], which bounds
//! `sem_wait` with a per-thread POSIX timer ([`crate::ipc::alarm`]); a port
//! that must wake for two services (the drives, for both chains'
//! commands) is notified through one event (see
//! `shared_types::services::wake_service`).
//!
//! Every process of a run must use the same service type: a service
//! created with one event concept cannot be opened with another.

use core::fmt::Debug;

use iceoryx2::service::internal::ServiceInternal;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::{
    arc_sync_policy, bag, dynamic_storage, event, hash, monitoring, reactor,
    resizable_shared_memory, serialize, shared_memory, static_storage, zero_copy_connection,
};

/// `ipc::Service` with a shared-memory semaphore as its event.
#[derive(Debug, Clone)]
pub struct Transport {}

impl iceoryx2::service::Service for Transport {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    // The one change against `ipc::Service` (`event::recommended::Ipc`,
    // the unix datagram socket).
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl ServiceInternal<Transport> for Transport {}
