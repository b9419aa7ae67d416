//! The server loop: sleep on a WaitSet until a client's wake-up (or the housekeeping tick),
//! take every request that arrived into a bounded queue (answering `busy` past it), and answer
//! them one by one: validate the header against the payload (structurally: nothing of the
//! payload is read), hand the borrowed sections and a loaned response slice to the handler,
//! which checks the values as it reads them, send, wake the client.
//!
//! One thread, no copies: the handler reads the request straight out of the client's shared
//! memory and writes straight into the server's. SIGINT/SIGTERM end the wait; whatever is
//! still queued is answered `shutting_down`.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server as ServerPort;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use unicorrn_pipeline::PipelineError;
use unicorrn_protocol::{
    CacheOutcome, Direction, ErrorCode, Field, OLDEST_VERSION, PROTOCOL_VERSION, RequestHeader,
    ResponseHeader, Status, ValidRequest, Violation, validate_request,
};

use crate::service::{
    Capacity, Ipc, MemoryBudget, RequestResponse, ServiceNames, create_request_response,
    event_service, node_name,
};

type Request = ActiveRequest<Ipc, [u8], RequestHeader, [f32], ResponseHeader>;

/// How the dead-client housekeeping runs: iceoryx2 has no daemon, so the server itself
/// reclaims what a killed client left behind.
const HOUSEKEEPING_PERIOD: Duration = Duration::from_secs(1);

/// Everything `unicorrn serve` can be told.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServerConfig {
    /// `--service NAME`.
    pub service: String,
    /// Clients and validation limits (fix the shared memory).
    pub capacity: Capacity,
    /// Requests accepted and not yet answered; more are answered `busy`.
    pub queue_capacity: usize,
    /// How long a request may wait in the queue when it names no deadline.
    pub default_deadline: Duration,
    /// One line per request on stderr.
    pub log: bool,
    /// The model's network image size `(width, height)`: img2img cycle requests on a grid
    /// get the official grid laid on it, as the local `match --mode cycle` does. `None` (a
    /// model-free server) keeps every grid on the source image.
    pub network_size: Option<(u32, u32)>,
}

impl ServerConfig {
    /// Defaults for a service name: 16 clients, a queue of 16, a 10 s deadline, logging on.
    pub fn new(service: &str) -> Self {
        Self {
            service: service.to_owned(),
            capacity: Capacity::default(),
            queue_capacity: 16,
            default_deadline: Duration::from_secs(10),
            log: true,
            network_size: None,
        }
    }
}

/// What a handler gets: the structurally validated request (sections borrowed from shared
/// memory) and the response rows (`row_count · row_floats` floats in the loaned response, the
/// query columns already written). It fills each row's match and confidence, checking the
/// value rules on what it reads, or refuses.
pub trait Handler: FnMut(&ValidRequest<'_>, &mut [f32]) -> Result<Answered, HandlerError> {}
impl<F: FnMut(&ValidRequest<'_>, &mut [f32]) -> Result<Answered, HandlerError>> Handler for F {}

/// What a handler reports with its rows: what its feature cache did with each side
/// (answered to version-2 clients; [`CacheOutcome::Untagged`] for a handler without one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Answered {
    /// The source side's outcome.
    pub source: CacheOutcome,
    /// The target side's.
    pub target: CacheOutcome,
}

/// Why a handler did not answer.
#[derive(Clone, Debug, PartialEq)]
pub enum HandlerError {
    /// A value rule (a non-finite point or query, a query outside the image) met while
    /// reading the request: answered `invalid` with the rule's code, field and detail.
    Invalid(Violation),
    /// The pipeline refused a valid request (the model handler): answered `failed` /
    /// `model_failed`; the error goes to the log.
    Pipeline(PipelineError),
    /// Any other failure of a handler, in its own words: answered as `Pipeline` is.
    Failed(String),
}

impl From<PipelineError> for HandlerError {
    fn from(e: PipelineError) -> Self {
        Self::Pipeline(e)
    }
}

impl From<Violation> for HandlerError {
    fn from(v: Violation) -> Self {
        Self::Invalid(v)
    }
}

impl From<String> for HandlerError {
    fn from(message: String) -> Self {
        Self::Failed(message)
    }
}

impl core::fmt::Display for HandlerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Invalid(v) => v.fmt(f),
            Self::Pipeline(e) => e.fmt(f),
            Self::Failed(message) => f.write_str(message),
        }
    }
}

/// What a log line says of a request: answered (with the cache's outcomes), or refused.
enum Logged {
    Answered(Answered),
    Refused(Status, Option<Violation>),
}

/// How `run_handler` failed: a value rule, or the response / model.
enum Refused {
    Invalid(Violation),
    Failed(ErrorCode, String),
}

/// Counts per outcome, for the shutdown line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Answered with rows.
    pub ok: u64,
    /// Refused by validation.
    pub invalid: u64,
    /// Refused because the queue was full.
    pub busy: u64,
    /// Waited past their deadline.
    pub deadline_exceeded: u64,
    /// The handler refused.
    pub failed: u64,
    /// Dropped at shutdown.
    pub shutting_down: u64,
}

/// A running server: the services are open and clients can connect.
pub struct Server {
    config: ServerConfig,
    node: Node<Ipc>,
    // Kept open for the server's lifetime; the ports below hold it too.
    _requests: RequestResponse,
    port: ServerPort<Ipc, [u8], RequestHeader, [f32], ResponseHeader>,
    wake_me: Listener<Ipc>,
    wake_client: Notifier<Ipc>,
}

impl core::fmt::Debug for Server {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Server")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Server {
    /// Creates the node and the three services, sized by `config.capacity`.
    ///
    /// # Errors
    /// A message naming the service that could not be created (another server already serves
    /// the name, or the limits of an existing service are smaller).
    pub fn start(config: ServerConfig) -> Result<Self, String> {
        let names = ServiceNames::new(&config.service);
        let node = NodeBuilder::new()
            .name(&node_name("server", &config.service))
            .create::<Ipc>()
            .map_err(|e| format!("cannot create the iceoryx2 node: {e:?}"))?;
        let capacity = config.capacity;
        let requests = create_request_response(&node, &names, &capacity)?;
        let port = requests
            .server_builder()
            .initial_max_slice_len(capacity.limits.max_response_floats())
            .max_loaned_responses_per_request(1)
            .create()
            .map_err(|e| {
                format!(
                    "cannot serve {:?} (is another server running?): {e:?}",
                    names.requests
                )
            })?;
        let wake_me = event_service(&node, &names.wake_server, &capacity, true)?
            .listener_builder()
            .create()
            .map_err(|e| format!("cannot listen on {:?}: {e:?}", names.wake_server))?;
        let wake_client = event_service(&node, &names.wake_client, &capacity, true)?
            .notifier_builder()
            .create()
            .map_err(|e| format!("cannot notify on {:?}: {e:?}", names.wake_client))?;
        Ok(Self {
            config,
            node,
            _requests: requests,
            port,
            wake_me,
            wake_client,
        })
    }

    /// The shared memory this server's services can reserve.
    pub fn budget(&self) -> MemoryBudget {
        self.config.capacity.budget()
    }

    /// Serves until SIGINT or SIGTERM, then answers what is queued `shutting_down`.
    ///
    /// # Errors
    /// Only when the WaitSet itself fails; a bad request, a dead client or a handler error
    /// is answered (or logged) and the loop goes on.
    pub fn run(&self, mut handler: impl Handler) -> Result<ServeStats, String> {
        let waitset = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(|e| format!("cannot create the WaitSet: {e:?}"))?;
        let wake = waitset
            .attach_notification(&self.wake_me)
            .map_err(|e| format!("cannot attach the listener: {e:?}"))?;
        let tick = waitset
            .attach_interval(HOUSEKEEPING_PERIOD)
            .map_err(|e| format!("cannot attach the housekeeping interval: {e:?}"))?;
        let mut queue = VecDeque::with_capacity(self.config.queue_capacity);
        let mut stats = ServeStats::default();
        let result = waitset.wait_and_process(|id| {
            if id.has_event_from(&wake) {
                // Drain every pending wake-up, or the WaitSet would fire again at once.
                let _ = self.wake_me.try_wait(|_| {});
            }
            if id.has_event_from(&tick) {
                let cleaned = self.node.try_cleanup_dead_nodes();
                if cleaned.cleanups > 0 && self.config.log {
                    eprintln!(
                        "[unicorrn serve] reclaimed the resources of {} dead process(es)",
                        cleaned.cleanups
                    );
                }
            }
            self.serve_pending(&mut queue, &mut handler, &mut stats);
            CallbackProgression::Continue
        });
        match result {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => {
                self.shut_down(&mut queue, &mut stats);
                Ok(stats)
            }
            Ok(WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled) => Ok(stats),
            Err(e) => Err(format!("the WaitSet failed: {e:?}")),
        }
    }

    /// Accepts what arrived, then answers the queue front to back, accepting again after each
    /// answer so that late arrivals meet a fair `busy` check.
    fn serve_pending(
        &self,
        queue: &mut VecDeque<(Request, Instant)>,
        handler: &mut impl Handler,
        stats: &mut ServeStats,
    ) {
        loop {
            self.accept(queue, stats);
            let Some((request, arrived)) = queue.pop_front() else {
                return;
            };
            self.answer(&request, arrived, handler, stats);
        }
    }

    /// Moves every received request into the queue, answering `busy` once it is full.
    fn accept(&self, queue: &mut VecDeque<(Request, Instant)>, stats: &mut ServeStats) {
        loop {
            match self.port.receive() {
                Ok(Some(request)) => {
                    if queue.len() < self.config.queue_capacity {
                        queue.push_back((request, Instant::now()));
                    } else {
                        stats.busy += 1;
                        self.refuse(&request, Instant::now(), Status::Busy, None);
                    }
                }
                Ok(None) => return,
                Err(e) => {
                    self.log_line(format_args!("receive failed: {e:?}"));
                    return;
                }
            }
        }
    }

    /// Answers one request: deadline, validation, handler, send, wake-up, log line.
    fn answer(
        &self,
        request: &Request,
        arrived: Instant,
        handler: &mut impl Handler,
        stats: &mut ServeStats,
    ) {
        let header = *request.user_header();
        let deadline = match header.deadline_ms {
            0 => self.config.default_deadline,
            ms => Duration::from_millis(u64::from(ms)),
        };
        if arrived.elapsed() > deadline {
            stats.deadline_exceeded += 1;
            self.refuse(request, arrived, Status::DeadlineExceeded, None);
            return;
        }
        let limits = &self.config.capacity.limits;
        let checked = validate_request(&header, request.payload(), limits).and_then(|valid| {
            match self.config.network_size {
                Some(network) => valid.on_network_grid(network, limits),
                None => Ok(valid),
            }
        });
        let valid = match checked {
            Ok(valid) => valid,
            Err(v) => {
                stats.invalid += 1;
                self.refuse(request, arrived, Status::Invalid, Some(v));
                return;
            }
        };
        let started = Instant::now();
        match self.run_handler(request, &valid, arrived, handler) {
            Ok(answered) => {
                stats.ok += 1;
                let len = request.payload().len();
                let compute = started.elapsed();
                self.finish(&header, len, arrived, compute, Logged::Answered(answered));
            }
            Err(Refused::Invalid(v)) => {
                stats.invalid += 1;
                self.refuse(request, arrived, Status::Invalid, Some(v));
            }
            Err(Refused::Failed(code, message)) => {
                stats.failed += 1;
                self.log_line(format_args!(
                    "request {} failed: {message}",
                    header.request_id
                ));
                self.refuse(
                    request,
                    arrived,
                    Status::Failed,
                    Some(Violation::new(code, Field::Response, 0u64)),
                );
            }
        }
    }

    /// Loans the response, writes the query columns, lets the handler fill the rest, sends.
    fn run_handler(
        &self,
        request: &Request,
        valid: &ValidRequest<'_>,
        arrived: Instant,
        handler: &mut impl Handler,
    ) -> Result<Answered, Refused> {
        let floats = valid.response_floats();
        if floats > self.config.capacity.limits.max_response_floats() {
            let message = format!("{floats} response floats exceed the response buffer");
            return Err(Refused::Failed(ErrorCode::ResponseTooLarge, message));
        }
        let loaned = request.loan_slice_uninit(floats).map_err(|e| {
            Refused::Failed(
                ErrorCode::ResponseTooLarge,
                format!("cannot loan the response: {e:?}"),
            )
        })?;
        let mut response = loaned.write_from_fn(|_| 0.0);
        let row_floats = valid.direction.row_floats();
        for (i, row) in response
            .payload_mut()
            .chunks_exact_mut(row_floats)
            .enumerate()
        {
            valid.query(i, row);
        }
        let started = Instant::now();
        let answered = handler(valid, response.payload_mut()).map_err(|e| match e {
            HandlerError::Invalid(v) => Refused::Invalid(v),
            HandlerError::Pipeline(e) => Refused::Failed(ErrorCode::ModelFailed, e.to_string()),
            HandlerError::Failed(message) => Refused::Failed(ErrorCode::ModelFailed, message),
        })?;
        let rows = u32::try_from(valid.row_count).unwrap_or(u32::MAX);
        let mut header = ResponseHeader::ok(valid.request_id, valid.direction, rows);
        // Answered in the request's version; version 1 has no cache report.
        header.version = valid.version;
        if valid.version >= 2 {
            header.set_cache(answered.source, answered.target);
        }
        header.queue_us = micros(started.duration_since(arrived));
        header.compute_us = micros(started.elapsed());
        *response.user_header_mut() = header;
        if let Err(e) = response.send() {
            // The client is gone (killed, or it gave up): nothing to answer.
            self.log_line(format_args!(
                "request {}: send failed: {e:?}",
                valid.request_id
            ));
        }
        self.wake(request.user_header());
        Ok(answered)
    }

    /// Sends an empty response with a non-`Ok` status and logs it.
    fn refuse(
        &self,
        request: &Request,
        arrived: Instant,
        status: Status,
        error: Option<Violation>,
    ) {
        let header = *request.user_header();
        let mut response_header =
            ResponseHeader::refusal(header.request_id, header.direction, status, error);
        if (OLDEST_VERSION..=PROTOCOL_VERSION).contains(&header.version) {
            response_header.version = header.version;
        }
        response_header.queue_us = micros(arrived.elapsed());
        match request.loan_slice_uninit(0) {
            Ok(loaned) => {
                let mut response = loaned.write_from_fn(|_| 0.0);
                *response.user_header_mut() = response_header;
                if let Err(e) = response.send() {
                    self.log_line(format_args!(
                        "request {}: send failed: {e:?}",
                        header.request_id
                    ));
                }
            }
            Err(e) => self.log_line(format_args!(
                "request {}: loan failed: {e:?}",
                header.request_id
            )),
        }
        self.wake(&header);
        let len = request.payload().len();
        self.finish(
            &header,
            len,
            arrived,
            Duration::ZERO,
            Logged::Refused(status, error),
        );
    }

    /// Wakes the client that sent `header`, if it gave a listener id.
    fn wake(&self, header: &RequestHeader) {
        let id = header.client_listener();
        if id == 0 {
            return;
        }
        self.wake_client.for_each_listener(|listener, details| {
            if details.listener_id.value() == id {
                let _ = listener.notify();
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
    }

    /// The log line of one request.
    fn finish(
        &self,
        h: &RequestHeader,
        payload_len: usize,
        arrived: Instant,
        compute: Duration,
        logged: Logged,
    ) {
        let (status, error, answered) = match logged {
            Logged::Answered(answered) => (Status::Ok, None, answered),
            Logged::Refused(status, error) => (status, error, Answered::default()),
        };
        let side = |is_image: bool, w: u32, hgt: u32, n: u32| {
            if is_image {
                format!("{w}x{hgt}")
            } else {
                format!("{n}pts")
            }
        };
        let (direction, source, target) = match Direction::from_u32(h.direction) {
            Some(d) => (
                d.name(),
                side(
                    d.source_is_image(),
                    h.source_width,
                    h.source_height,
                    h.source_point_count,
                ),
                side(
                    d.target_is_image(),
                    h.target_width,
                    h.target_height,
                    h.target_point_count,
                ),
            ),
            None => ("?", "?".to_owned(), "?".to_owned()),
        };
        let error = error
            .map(|v| format!(" {} in {} ({})", v.code.name(), v.field.name(), v.detail))
            .unwrap_or_default();
        let cache = match (answered.source, answered.target) {
            (CacheOutcome::Untagged, CacheOutcome::Untagged) => String::new(),
            (s, t) => format!(" cache={}/{}", s.name(), t.name()),
        };
        let queries = match h.query_mode {
            1 => format!("grid/{}", h.grid_step),
            _ => h.query_count.to_string(),
        };
        self.log_line(format_args!(
            "id={} {direction} {source}->{target} queries={queries} payload={payload_len}B {}{error}{cache} \
             compute={}us total={}us",
            h.request_id,
            status.name(),
            compute.as_micros(),
            arrived.elapsed().as_micros(),
        ));
    }

    fn log_line(&self, line: core::fmt::Arguments<'_>) {
        if self.config.log {
            eprintln!("[unicorrn serve] {line}");
        }
    }

    /// Answers everything still queued or received with `shutting_down`.
    fn shut_down(&self, queue: &mut VecDeque<(Request, Instant)>, stats: &mut ServeStats) {
        while let Ok(Some(request)) = self.port.receive() {
            queue.push_back((request, Instant::now()));
        }
        for (request, arrived) in queue.drain(..) {
            stats.shutting_down += 1;
            self.refuse(&request, arrived, Status::ShuttingDown, None);
        }
        self.log_line(format_args!(
            "shutting down: {} ok, {} invalid, {} busy, {} past deadline, {} failed, {} dropped",
            stats.ok,
            stats.invalid,
            stats.busy,
            stats.deadline_exceeded,
            stats.failed,
            stats.shutting_down
        ));
    }
}

fn micros(d: Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}
