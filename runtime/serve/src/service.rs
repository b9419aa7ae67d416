//! The three iceoryx2 services behind one name, their QoS, and the shared memory they reserve.
//!
//! iceoryx2's defaults (8 clients, 20 nodes, 2 loans…) are far too small for a server with many
//! SLAM clients, so every value the server depends on is set here explicitly. Clients open the
//! services without QoS: whatever the server created is what they get.

use core::fmt;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, request_response};
use unicorrn_protocol::{Limits, RequestHeader, ResponseHeader};

/// The iceoryx2 service flavour: processes on one machine, shared memory in `/dev/shm`.
pub type Ipc = ipc::Service;

/// The request-response service: `[u8]` requests, `[f32]` responses, our two headers.
pub type RequestResponse =
    request_response::PortFactory<Ipc, [u8], RequestHeader, [f32], ResponseHeader>;

/// The name `unicorrn serve` and `unicorrn request` use when `--service` is not given.
pub const DEFAULT_SERVICE: &str = "unicorrn";

/// Requests a client may have in flight: the client API is blocking, one at a time.
const ACTIVE_REQUESTS_PER_CLIENT: usize = 1;
/// One response per request, borrowed one at a time.
const RESPONSES_PER_REQUEST: usize = 1;
/// Request payloads start on a cache line, so every section offset the layout gives is
/// aligned in memory too.
const REQUEST_ALIGNMENT: usize = 64;

/// Service names: the request-response service and the two wake-up event services.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    /// `NAME`.
    pub requests: String,
    /// `NAME/wake-server`: clients notify it after sending.
    pub wake_server: String,
    /// `NAME/wake-client`: the server notifies one client's listener after answering it.
    pub wake_client: String,
}

impl ServiceNames {
    /// The names derived from `--service NAME`.
    pub fn new(name: &str) -> Self {
        Self {
            requests: name.to_owned(),
            wake_server: format!("{name}/wake-server"),
            wake_client: format!("{name}/wake-client"),
        }
    }
}

/// What the server reserves, fixed when it creates the services.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capacity {
    /// Clients connected at once.
    pub max_clients: usize,
    /// The validation limits; the largest request and response follow from them.
    pub limits: Limits,
}

impl Default for Capacity {
    /// 16 clients, [`Limits::default`].
    fn default() -> Self {
        Self {
            max_clients: 16,
            limits: Limits::default(),
        }
    }
}

impl Capacity {
    /// Processes that may hold the services: every client, the server, and one spare so a
    /// restarted server can start while its dead predecessor is being cleaned up.
    pub fn max_nodes(&self) -> usize {
        self.max_clients + 2
    }

    /// The worst case iceoryx2 preallocates, computed from the formulas in
    /// `iceoryx2/src/service/static_config/request_response.rs`.
    pub fn budget(&self) -> MemoryBudget {
        let per_client_slots = 2 * ACTIVE_REQUESTS_PER_CLIENT;
        // The server's data segment holds every response it can have outstanding.
        let response_chunks = self.max_clients
            * per_client_slots
            * (RESPONSES_PER_REQUEST + RESPONSES_PER_REQUEST + RESPONSES_PER_REQUEST);
        let response_chunk_bytes = self.limits.max_response_floats() * 4 + 64;
        // Each client's segment: what the one server can hold from it plus one loan. Clients
        // grow their segment in powers of two up to the largest request.
        let request_chunks = per_client_slots + 1;
        let request_chunk_bytes = usize::try_from(self.limits.max_payload_bytes)
            .unwrap_or(usize::MAX)
            .next_power_of_two();
        MemoryBudget {
            response_chunks,
            response_chunk_bytes,
            request_chunks_per_client: request_chunks,
            request_chunk_bytes,
            max_clients: self.max_clients,
        }
    }
}

/// The shared memory the services can occupy, for the start-up log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryBudget {
    /// Chunks in the server's response segment.
    pub response_chunks: usize,
    /// Bytes per response chunk (the largest response).
    pub response_chunk_bytes: usize,
    /// Chunks in each client's request segment.
    pub request_chunks_per_client: usize,
    /// Bytes per request chunk at its largest (the largest request, rounded up to a power of two).
    pub request_chunk_bytes: usize,
    /// Clients.
    pub max_clients: usize,
}

impl MemoryBudget {
    /// The server's response segment in bytes.
    pub fn server_bytes(&self) -> usize {
        self.response_chunks
            .saturating_mul(self.response_chunk_bytes)
    }

    /// One client's request segment at its largest.
    pub fn client_bytes(&self) -> usize {
        self.request_chunks_per_client
            .saturating_mul(self.request_chunk_bytes)
    }

    /// Server plus every client at their largest.
    pub fn total_bytes(&self) -> usize {
        self.server_bytes()
            .saturating_add(self.client_bytes().saturating_mul(self.max_clients))
    }
}

impl fmt::Display for MemoryBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mib = |b: usize| b as f64 / (1u64 << 20) as f64;
        write!(
            f,
            "shared memory budget: server responses {} × {:.2} MiB = {:.1} MiB; each client ≤ {} × {:.0} MiB = {:.0} MiB \
             (grows with its largest request); {} clients + server ≤ {:.0} MiB \
             (reserved sparse in /dev/shm, only what is written is used)",
            self.response_chunks,
            mib(self.response_chunk_bytes),
            mib(self.server_bytes()),
            self.request_chunks_per_client,
            mib(self.request_chunk_bytes),
            mib(self.client_bytes()),
            self.max_clients,
            mib(self.total_bytes()),
        )
    }
}

/// Keeps iceoryx2 to errors (it warns at every start that it runs on its built-in config)
/// unless `IOX2_LOG_LEVEL` says otherwise. For binaries; it sets a process-wide level.
pub fn quiet_iceoryx2_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// `unicorrn-<role>:<service>`, so `iox2 node list` (and the fault tests) can tell whose a
/// node is; falls back to an unnamed node when the name is not a valid node name.
pub fn node_name(role: &str, service: &str) -> NodeName {
    NodeName::new(&format!("unicorrn-{role}:{service}"))
        .or_else(|_| NodeName::new(""))
        .unwrap_or_default()
}

/// A service name iceoryx2 accepts, or an error naming it.
pub(crate) fn service_name(name: &str) -> Result<ServiceName, String> {
    ServiceName::new(name).map_err(|e| format!("invalid service name {name:?}: {e:?}"))
}

/// Creates (server) or opens the request-response service with every QoS value set.
pub(crate) fn create_request_response(
    node: &Node<Ipc>,
    names: &ServiceNames,
    capacity: &Capacity,
) -> Result<RequestResponse, String> {
    let alignment = Alignment::new(REQUEST_ALIGNMENT).ok_or("64 is a power of two")?;
    node.service_builder(&service_name(&names.requests)?)
        .request_response::<[u8], [f32]>()
        .request_user_header::<RequestHeader>()
        .response_user_header::<ResponseHeader>()
        .request_payload_alignment(alignment)
        .max_clients(capacity.max_clients)
        .max_servers(1)
        .max_nodes(capacity.max_nodes())
        .max_active_requests_per_client(ACTIVE_REQUESTS_PER_CLIENT)
        .max_loaned_requests(1)
        .max_response_buffer_size(RESPONSES_PER_REQUEST)
        .max_borrowed_responses_per_pending_response(RESPONSES_PER_REQUEST)
        // Fire-and-forget off: a request whose client dropped it is cancelled, and an old
        // ActiveRequest cannot write into a recycled channel (iceoryx2 #1905).
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| format!("cannot create the service {:?}: {e:?}", names.requests))
}

/// Opens the request-response service a server created.
pub(crate) fn open_request_response(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<RequestResponse, String> {
    node.service_builder(&service_name(&names.requests)?)
        .request_response::<[u8], [f32]>()
        .request_user_header::<RequestHeader>()
        .response_user_header::<ResponseHeader>()
        .open()
        .map_err(|e| {
            format!(
                "no server is serving {:?} (start `unicorrn serve --service {}`): {e:?}",
                names.requests, names.requests
            )
        })
}

/// Creates or opens one of the two event services, sized for every client.
pub(crate) fn event_service(
    node: &Node<Ipc>,
    name: &str,
    capacity: &Capacity,
    create: bool,
) -> Result<event::PortFactory<Ipc>, String> {
    let builder = node.service_builder(&service_name(name)?).event();
    let result = if create {
        builder
            .max_listeners(capacity.max_clients + 2)
            .max_notifiers(capacity.max_clients + 2)
            .max_nodes(capacity.max_nodes())
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    } else {
        builder.open().map_err(|e| format!("{e:?}"))
    };
    result.map_err(|e| format!("cannot open the event service {name:?}: {e}"))
}
