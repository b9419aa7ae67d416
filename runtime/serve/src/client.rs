//! The blocking Rust client: one request at a time, each with a timeout. Inputs are written
//! straight into the loaned request (the only copy is camera/map memory → shared memory), the
//! server is woken through `NAME/wake-server`, and the client sleeps on its own listener until
//! the server wakes it.

use core::mem::MaybeUninit;
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client as ClientPort;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use unicorrn_protocol::{
    CacheOutcome, Direction, ErrorCode, FLAG_COARSE_TO_FINE, FLAG_CYCLE, Field, FrameTag,
    QueryShape, RequestHeader, ResponseHeader, SideShape, Status, TAGS_BYTES, cloud_hash,
    image_hash, layout_tagged_request,
};

use crate::service::{
    Capacity, Ipc, RequestResponse, ServiceNames, event_service, node_name, open_request_response,
};

/// How often a waiting client checks that the server is still alive.
const LIVENESS_CHECK: Duration = Duration::from_millis(100);

/// An RGB8 image as a camera driver delivers it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Image<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 3` bytes, row-major RGB, no row padding.
    pub rgb: &'a [u8],
}

/// One side of a request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Input<'a> {
    /// An image.
    Image(Image<'a>),
    /// A point cloud.
    Cloud(&'a [[f32; 3]]),
}

/// Where the queries come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum QuerySpec<'a> {
    /// Pixel `x, y` pairs (image source) or `x, y, z` triples (cloud source), flattened.
    Explicit(&'a [f32]),
    /// A grid with this step over the source (see `PROTOCOL.md`).
    Grid(u32),
}

/// How the server's pipeline runs each request (the local commands' mode options).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PipelineOptions {
    /// Cycle mode (img2img) or cycle filter (pcd2pcd) with this radius (0: the official one).
    pub cycle: Option<f32>,
    /// img2img coarse-to-fine.
    pub coarse_to_fine: bool,
    /// The clouds' voxel size (0: the official 0.02).
    pub voxel_size: f32,
    /// The serialization-order seed.
    pub seed: u64,
}

/// The client's frame ids for a request's sides (see [`Client::request_tagged`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameIds {
    /// The source's frame id, if it has one.
    pub source: Option<u64>,
    /// The target's.
    pub target: Option<u64>,
}

/// A successful answer: one row per query.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// The response header (timings, dims).
    pub header: ResponseHeader,
    /// `row_count · row_floats` floats: query, match, confidence per row.
    pub rows: Vec<f32>,
}

impl Reply {
    /// Floats per row.
    pub fn row_floats(&self) -> usize {
        self.header.row_floats as usize
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.header.row_count as usize
    }

    /// `true` when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// What the server's feature cache did with `(source, target)`: `Untagged` for an
    /// untagged side (see [`Client::request_tagged`]).
    pub fn cache(&self) -> (CacheOutcome, CacheOutcome) {
        self.header.cache()
    }

    /// Row `i`: `(query, match, confidence)`, `None` past the end.
    pub fn row(&self, i: usize) -> Option<(&[f32], &[f32], f32)> {
        let f = self.row_floats();
        let row = self.rows.get(i * f..(i + 1) * f)?;
        let (query, rest) = row.split_at(self.header.source_dims as usize);
        let (matched, confidence) = rest.split_at(rest.len().checked_sub(1)?);
        Some((query, matched, confidence[0]))
    }
}

/// Why a request refused: the response's status and, for `invalid` and `failed`, the rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Refusal {
    /// `Invalid`, `Busy`, `DeadlineExceeded`, `Failed` or `ShuttingDown`.
    pub status: Status,
    /// The broken rule, if any.
    pub code: Option<ErrorCode>,
    /// Where.
    pub field: Option<Field>,
    /// The offending value.
    pub detail: u64,
}

/// What can go wrong on the client side.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientError {
    /// The services could not be opened (no server ever created them, or a bad name).
    Connect(String),
    /// The services exist but no server is attached (it exited or was killed).
    NoServer,
    /// The server went away while the request was pending.
    ServerGone,
    /// No answer within the timeout, and the server still looks alive.
    Timeout,
    /// The server answered with a non-`Ok` status.
    Refused(Refusal),
    /// iceoryx2 refused a loan or a send.
    Transport(String),
    /// The inputs cannot be laid out (sizes overflow).
    Input(String),
}

impl core::fmt::Display for ClientError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Connect(e) => write!(f, "cannot connect: {e}"),
            Self::NoServer => write!(
                f,
                "no server is attached to the service (it exited or was killed); reconnect when it is back"
            ),
            Self::ServerGone => write!(
                f,
                "the server went away while the request was pending; reconnect when it is back"
            ),
            Self::Timeout => write!(f, "no answer within the timeout"),
            Self::Refused(r) => match (r.code, r.field) {
                (Some(code), Some(field)) => write!(
                    f,
                    "the server refused the request: {} ({} in {}, value {})",
                    r.status.name(),
                    code.name(),
                    field.name(),
                    r.detail
                ),
                _ => write!(f, "the server refused the request: {}", r.status.name()),
            },
            Self::Transport(e) => write!(f, "iceoryx2: {e}"),
            Self::Input(e) => write!(f, "bad input: {e}"),
        }
    }
}

impl core::error::Error for ClientError {}

/// A connection to one server.
pub struct Client {
    names: ServiceNames,
    node: Node<Ipc>,
    requests: RequestResponse,
    port: ClientPort<Ipc, [u8], RequestHeader, [f32], ResponseHeader>,
    wake_server: Notifier<Ipc>,
    wake_me: Listener<Ipc>,
    next_id: u64,
    options: PipelineOptions,
}

impl core::fmt::Debug for Client {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Client")
            .field("service", &self.names.requests)
            .field("next_id", &self.next_id)
            .finish_non_exhaustive()
    }
}

impl Client {
    /// Opens the services of `service` (the `--service` name of the server).
    ///
    /// # Errors
    /// [`ClientError::Connect`] when no server has created them.
    pub fn connect(service: &str) -> Result<Self, ClientError> {
        let names = ServiceNames::new(service);
        let node = NodeBuilder::new()
            .name(&node_name("client", service))
            .create::<Ipc>()
            .map_err(|e| ClientError::Connect(format!("cannot create the iceoryx2 node: {e:?}")))?;
        let requests = open_request_response(&node, &names).map_err(ClientError::Connect)?;
        let port = requests
            .client_builder()
            .initial_max_slice_len(1 << 12)
            // Grow with the largest request instead of reserving the server's limit.
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| ClientError::Connect(format!("cannot create the client port: {e:?}")))?;
        // Opening needs no capacity: the server fixed it.
        let capacity = Capacity::default();
        let wake_server = event_service(&node, &names.wake_server, &capacity, false)
            .map_err(ClientError::Connect)?
            .notifier_builder()
            .create()
            .map_err(|e| ClientError::Connect(format!("cannot create the notifier: {e:?}")))?;
        let wake_me = event_service(&node, &names.wake_client, &capacity, false)
            .map_err(ClientError::Connect)?
            .listener_builder()
            .create()
            .map_err(|e| ClientError::Connect(format!("cannot create the listener: {e:?}")))?;
        Ok(Self {
            names,
            node,
            requests,
            port,
            wake_server,
            wake_me,
            next_id: 1,
            options: PipelineOptions::default(),
        })
    }

    /// The pipeline options of every following request.
    pub fn set_options(&mut self, options: PipelineOptions) {
        self.options = options;
    }

    /// The service name this client talks to.
    pub fn service(&self) -> &str {
        &self.names.requests
    }

    /// Image ↔ image correspondences.
    ///
    /// # Errors
    /// See [`request`](Self::request).
    pub fn match_images(
        &mut self,
        source: Image<'_>,
        target: Image<'_>,
        queries: QuerySpec<'_>,
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        self.request(Input::Image(source), Input::Image(target), queries, timeout)
    }

    /// Image → cloud correspondences: where the image's pixels are in the map cloud.
    ///
    /// # Errors
    /// See [`request`](Self::request).
    pub fn locate(
        &mut self,
        image: Image<'_>,
        cloud: &[[f32; 3]],
        queries: QuerySpec<'_>,
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        self.request(Input::Image(image), Input::Cloud(cloud), queries, timeout)
    }

    /// Cloud ↔ cloud correspondences (registration, loop closure).
    ///
    /// # Errors
    /// See [`request`](Self::request).
    pub fn register(
        &mut self,
        source: &[[f32; 3]],
        target: &[[f32; 3]],
        queries: QuerySpec<'_>,
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        self.request(Input::Cloud(source), Input::Cloud(target), queries, timeout)
    }

    /// Sends one request of any direction and waits up to `timeout` for its answer. The
    /// timeout is also the request's deadline in the server's queue.
    ///
    /// # Errors
    /// [`ClientError::NoServer`] before sending when no server is attached;
    /// [`ClientError::ServerGone`] when it dies while we wait; [`ClientError::Timeout`];
    /// [`ClientError::Refused`] for every non-`Ok` answer; [`ClientError::Transport`] when
    /// iceoryx2 refuses the loan or the send.
    pub fn request(
        &mut self,
        source: Input<'_>,
        target: Input<'_>,
        queries: QuerySpec<'_>,
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        self.request_tagged(source, target, queries, FrameIds::default(), timeout)
    }

    /// The first half of [`request`](Self::request): sends and returns at once, so the caller
    /// can work while the server does. One ticket may be outstanding per client.
    ///
    /// # Errors
    /// As [`request`](Self::request), before the wait.
    pub fn send(
        &mut self,
        source: Input<'_>,
        target: Input<'_>,
        queries: QuerySpec<'_>,
        timeout: Duration,
    ) -> Result<Ticket, ClientError> {
        self.send_tagged(source, target, queries, FrameIds::default(), timeout)
    }

    /// [`request`](Self::request) with frame ids for the sides that have one: the client
    /// hashes their content and tags them (protocol version 2), so that a server with a
    /// feature cache skips the backbone of an input it has seen under that id. The answer
    /// is the same either way; [`Reply::cache`] says what the cache did.
    ///
    /// # Errors
    /// As [`request`](Self::request).
    pub fn request_tagged(
        &mut self,
        source: Input<'_>,
        target: Input<'_>,
        queries: QuerySpec<'_>,
        ids: FrameIds,
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        let ticket = self.send_tagged(source, target, queries, ids, timeout)?;
        self.receive(ticket)
    }

    /// The first half of [`request_tagged`](Self::request_tagged), as [`send`](Self::send).
    ///
    /// # Errors
    /// As [`request`](Self::request), before the wait.
    pub fn send_tagged(
        &mut self,
        source: Input<'_>,
        target: Input<'_>,
        queries: QuerySpec<'_>,
        ids: FrameIds,
        timeout: Duration,
    ) -> Result<Ticket, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        if let QuerySpec::Explicit(q) = queries {
            let dims = if matches!(source, Input::Image(_)) {
                2
            } else {
                3
            };
            if q.len() % dims != 0 {
                let message = format!("{} query floats are not a multiple of {dims}", q.len());
                return Err(ClientError::Input(message));
            }
        }
        let layout = layout_tagged_request(
            id,
            shape(source)?,
            shape(target)?,
            query_shape(queries, source),
            [ids.source.is_some(), ids.target.is_some()],
        )
        .map_err(|v| ClientError::Input(v.to_string()))?;
        let tag = |id: Option<u64>, input| {
            id.map(|frame_id| FrameTag {
                frame_id,
                hash: content_hash(input),
            })
        };
        let tags = (ids.source.is_some() || ids.target.is_some())
            .then(|| FrameTag::write_block(tag(ids.source, source), tag(ids.target, target)));
        let mut header = layout.header;
        header.deadline_ms = u32::try_from(timeout.as_millis())
            .unwrap_or(u32::MAX)
            .max(1);
        header.set_client_listener(self.wake_me.id().value());
        let o = self.options;
        header.flags |= if o.cycle.is_some() { FLAG_CYCLE } else { 0 }
            | if o.coarse_to_fine {
                FLAG_COARSE_TO_FINE
            } else {
                0
            };
        header.cycle_radius = o.cycle.unwrap_or(0.0);
        header.voxel_size = o.voxel_size;
        header.seed = o.seed;
        let pending = self.send_raw(&header, layout.payload_len, |payload| {
            write_payload(payload, &header, tags.as_ref(), (source, target), queries);
        })?;
        Ok(Ticket {
            pending,
            id,
            timeout,
            sent: Instant::now(),
        })
    }

    /// Sends a request with a hand-made header and payload (for tests of hostile clients) and
    /// waits for its answer. `fill` must initialise every byte of the payload it is given.
    ///
    /// # Errors
    /// As [`request`](Self::request).
    pub fn request_raw(
        &mut self,
        header: &RequestHeader,
        payload: &[u8],
        timeout: Duration,
    ) -> Result<Reply, ClientError> {
        let mut header = *header;
        header.set_client_listener(self.wake_me.id().value());
        let pending = self.send_raw(&header, payload.len(), |out| {
            out.write_copy_of_slice(payload);
        })?;
        self.receive(Ticket {
            pending,
            id: header.request_id,
            timeout,
            sent: Instant::now(),
        })
    }

    /// Loans `len` bytes, lets `fill` initialise them, sends, wakes the server.
    fn send_raw(
        &mut self,
        header: &RequestHeader,
        len: usize,
        fill: impl FnOnce(&mut [MaybeUninit<u8>]),
    ) -> Result<Pending, ClientError> {
        if self.requests.dynamic_config().number_of_servers() == 0 {
            return Err(ClientError::NoServer);
        }
        let mut request = self
            .port
            .loan_slice_uninit(len)
            .map_err(|e| ClientError::Transport(format!("cannot loan {len} bytes: {e:?}")))?;
        fill(request.payload_mut());
        *request.user_header_mut() = *header;
        let request = assume_written(request);
        // Drop wake-ups left over from requests that timed out.
        let _ = self.wake_me.try_wait(|_| {});
        let pending = request
            .send()
            .map_err(|e| ClientError::Transport(format!("cannot send: {e:?}")))?;
        self.wake_server
            .notify()
            .map_err(|e| ClientError::Transport(format!("cannot wake the server: {e:?}")))?;
        Ok(pending)
    }

    /// The second half of [`request`](Self::request): sleeps on the listener until the
    /// answer arrives, the server dies, or the ticket's timeout (counted from the send)
    /// passes. Checks every 100 ms that a server is still attached, reclaiming
    /// dead nodes so that a killed server drops out of the count.
    ///
    /// # Errors
    /// As [`request`](Self::request), after the send.
    pub fn receive(&self, ticket: Ticket) -> Result<Reply, ClientError> {
        let Ticket {
            pending,
            id,
            timeout,
            sent: started,
        } = ticket;
        let mut checks = 0u32;
        loop {
            let received = pending
                .receive()
                .map_err(|e| ClientError::Transport(format!("cannot receive: {e:?}")))?;
            if let Some(response) = received {
                let header = *response.user_header();
                if header.request_id != id {
                    // An answer to an earlier request that timed out: not ours.
                    continue;
                }
                return reply(header, response.payload());
            }
            // Liveness from the service's server count, not from `is_connected`: that is also
            // false before the server has taken the request and right after it answered.
            let elapsed = started.elapsed();
            let timed_out = elapsed >= timeout;
            if (checks > 0 || timed_out) && self.server_gone() {
                // It may have answered just before it left.
                if let Ok(Some(response)) = pending.receive() {
                    let header = *response.user_header();
                    if header.request_id == id {
                        return reply(header, response.payload());
                    }
                }
                return Err(ClientError::ServerGone);
            }
            if timed_out {
                return Err(ClientError::Timeout);
            }
            checks += 1;
            let slice = (timeout - elapsed).min(LIVENESS_CHECK);
            self.wake_me
                .timed_wait(|_| {}, slice)
                .map_err(|e| ClientError::Transport(format!("cannot wait: {e:?}")))?;
        }
    }
}

/// A sent request whose answer is still to be received with [`Client::receive`].
pub struct Ticket {
    pending: Pending,
    id: u64,
    timeout: Duration,
    sent: Instant,
}

impl core::fmt::Debug for Ticket {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ticket")
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

impl Client {
    /// `true` when no server is attached, after reclaiming dead nodes (a killed server's
    /// port counts until someone does).
    fn server_gone(&self) -> bool {
        let _ = self.node.try_cleanup_dead_nodes();
        self.requests.dynamic_config().number_of_servers() == 0
    }
}

type Pending =
    iceoryx2::pending_response::PendingResponse<Ipc, [u8], RequestHeader, [f32], ResponseHeader>;

/// Turns a response into a [`Reply`] or the [`ClientError::Refused`] it stands for.
fn reply(header: ResponseHeader, payload: &[f32]) -> Result<Reply, ClientError> {
    match Status::from_u32(header.status) {
        Some(Status::Ok) => {
            let expected = header.row_count as usize * header.row_floats as usize;
            if payload.len() != expected {
                return Err(ClientError::Transport(format!(
                    "the response holds {} floats, its header promises {expected}",
                    payload.len()
                )));
            }
            Ok(Reply {
                header,
                rows: payload.to_vec(),
            })
        }
        Some(status) => Err(ClientError::Refused(Refusal {
            status,
            code: ErrorCode::from_u32(header.error_code),
            field: Field::from_u32(header.error_field),
            detail: header.error_detail,
        })),
        None => Err(ClientError::Transport(format!(
            "unknown response status {}",
            header.status
        ))),
    }
}

/// The protocol's content hash of one input.
fn content_hash(input: Input<'_>) -> u64 {
    match input {
        Input::Image(image) => image_hash(image.width, image.height, image.rgb),
        Input::Cloud(points) => cloud_hash(bytemuck::cast_slice(points)),
    }
}

/// The protocol shape of one input.
fn shape(input: Input<'_>) -> Result<SideShape, ClientError> {
    match input {
        Input::Image(image) => {
            let expected = image.width as usize * image.height as usize * 3;
            if image.rgb.len() != expected {
                return Err(ClientError::Input(format!(
                    "a {}x{} RGB8 image has {expected} bytes, got {}",
                    image.width,
                    image.height,
                    image.rgb.len()
                )));
            }
            Ok(SideShape::Image {
                width: image.width,
                height: image.height,
            })
        }
        Input::Cloud(points) => {
            let points = u32::try_from(points.len())
                .map_err(|_| ClientError::Input(format!("{} points", points.len())))?;
            Ok(SideShape::Cloud { points })
        }
    }
}

/// The protocol shape of the queries (a count that does not fit is the server's to refuse).
fn query_shape(queries: QuerySpec<'_>, source: Input<'_>) -> QueryShape {
    match queries {
        QuerySpec::Explicit(q) => {
            let dims = if matches!(source, Input::Image(_)) {
                2
            } else {
                3
            };
            QueryShape::Explicit {
                count: u32::try_from(q.len() / dims).unwrap_or(u32::MAX),
            }
        }
        QuerySpec::Grid(step) => QueryShape::Grid { step },
    }
}

/// Writes every byte of the payload: the sections where the header puts them, zeros between.
fn write_payload(
    out: &mut [MaybeUninit<u8>],
    header: &RequestHeader,
    tags: Option<&[u8; TAGS_BYTES]>,
    (source, target): (Input<'_>, Input<'_>),
    queries: QuerySpec<'_>,
) {
    fn input_bytes<'a>(input: Input<'a>) -> &'a [u8] {
        match input {
            Input::Image(image) => image.rgb,
            Input::Cloud(points) => bytemuck::cast_slice(points),
        }
    }
    let (source_section, target_section) = match Direction::from_u32(header.direction) {
        Some(d) => (
            if d.source_is_image() {
                header.source_image
            } else {
                header.source_points
            },
            if d.target_is_image() {
                header.target_image
            } else {
                header.target_points
            },
        ),
        None => return out.fill(MaybeUninit::new(0)),
    };
    let query_bytes: &[u8] = match queries {
        QuerySpec::Explicit(q) => bytemuck::cast_slice(q),
        QuerySpec::Grid(_) => &[],
    };
    let mut cursor = 0usize;
    // layout_tagged_request put the tag block first, when there is one.
    if let Some(block) = tags {
        out[..TAGS_BYTES].write_copy_of_slice(block);
        cursor = TAGS_BYTES;
    }
    // layout_request placed them in this order, each within the payload.
    for (section, bytes) in [
        (source_section, input_bytes(source)),
        (target_section, input_bytes(target)),
        (header.queries, &query_bytes[..header.queries.len as usize]),
    ] {
        if section.len == 0 {
            continue;
        }
        let start = section.offset as usize;
        out[cursor..start].fill(MaybeUninit::new(0));
        out[start..start + bytes.len()].write_copy_of_slice(bytes);
        cursor = start + bytes.len();
    }
    out[cursor..].fill(MaybeUninit::new(0));
}

type UninitRequest = iceoryx2::request_mut_uninit::RequestMutUninit<
    Ipc,
    [MaybeUninit<u8>],
    RequestHeader,
    [f32],
    ResponseHeader,
>;
type Request = iceoryx2::request_mut::RequestMut<Ipc, [u8], RequestHeader, [f32], ResponseHeader>;

/// Marks a loaned request as initialised after its filler wrote every byte.
#[allow(
    unsafe_code,
    reason = "the one step from a written loan to a sendable one"
)]
fn assume_written(request: UninitRequest) -> Request {
    // SAFETY: the only callers, `request` and `request_raw`, pass fillers that write every
    // byte of the payload: `write_payload` fills the gaps before, between and after the
    // sections with zeros and copies each section whole (its length is the input's length
    // by construction in `layout_tagged_request`) and the tag block whole; `request_raw` copies a slice of exactly the
    // loaned length. `u8` has no invalid bit patterns.
    unsafe { request.assume_init() }
}
