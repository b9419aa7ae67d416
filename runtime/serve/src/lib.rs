//! Serving UniCorrn to co-located processes over iceoryx2 shared memory.
//!
//! - [`service`]: the three services behind one `--service` name, their QoS (sized for 16
//!   clients by default) and the shared memory they reserve;
//! - [`server`]: the loop: WaitSet wake-ups, a bounded queue with `busy` answers, validation,
//!   the handler on borrowed request sections and a loaned response, SIGINT/SIGTERM;
//! - [`client`]: the blocking client (`connect`, `match_images`, `locate`, `register`);
//! - [`model_handler`]: the handler that runs the model's pipelines on the borrowed sections;
//! - [`cache`]: its feature cache, the encodings of tagged inputs within a byte budget;
//! - [`echo`]: a model-free handler whose answers tests and benchmarks can check (and which
//!   checks the value rules in its one pass over the data).
//!
//! The wire format is `unicorrn-protocol` (`runtime/protocol/PROTOCOL.md`).
#![deny(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate"
)]

pub mod cache;
pub mod client;
pub mod echo;
pub mod model_handler;
pub mod server;
pub mod service;

pub use cache::{CacheKey, FeatureCache, Recipe};
pub use client::{
    Client, ClientError, FrameIds, Image, Input, PipelineOptions, QuerySpec, Refusal, Reply, Ticket,
};
pub use model_handler::{DEFAULT_CACHE_MIB, ModelHandler};
pub use server::{Answered, Handler, HandlerError, ServeStats, Server, ServerConfig};
pub use service::{Capacity, DEFAULT_SERVICE, MemoryBudget, ServiceNames, quiet_iceoryx2_logs};
pub use unicorrn_protocol as protocol;
