//! Serving UniCorrn to co-located processes over iceoryx2 shared memory.
//!
//! - [`service`]: the three services behind one `--service` name, their QoS (sized for 16
//!   clients by default) and the shared memory they reserve;
//! - [`server`]: the loop: WaitSet wake-ups, a bounded queue with `busy` answers, validation,
//!   the handler on borrowed request sections and a loaned response, SIGINT/SIGTERM;
//! - [`client`]: the blocking client (`connect`, `match_images`, `locate`, `register`);
//! - [`echo`]: a model-free handler whose answers tests and benchmarks can check.
//!
//! The wire format is `unicorrn-protocol` (`runtime/protocol/PROTOCOL.md`).
#![deny(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate"
)]

pub mod client;
pub mod echo;
pub mod server;
pub mod service;

pub use client::{Client, ClientError, Image, Input, QuerySpec, Refusal, Reply, Ticket};
pub use server::{Handler, ServeStats, Server, ServerConfig};
pub use service::{Capacity, DEFAULT_SERVICE, MemoryBudget, ServiceNames};
pub use unicorrn_protocol as protocol;
