//! The wire format of the UniCorrn shared-memory service.
//!
//! A client on the same machine sends one request per correspondence problem over an iceoryx2
//! request-response service whose request payload is a `[u8]` slice and whose response
//! payload is an `[f32]` slice, each with a user header from this crate:
//!
//! - [`header`]: the `#[repr(C)]` [`RequestHeader`] and [`ResponseHeader`] (stable iceoryx2
//!   type names `UnicorrnRequestHeaderV1` / `UnicorrnResponseHeaderV1` with the `iceoryx2`
//!   feature), and the enumerations stored in them;
//! - [`layout`]: the client's half, from input shapes to a header and a payload length;
//! - [`validate`]: the server's half, every count, offset and length checked against the
//!   payload and the server's [`Limits`] without reading it, then the sections borrowed; the
//!   value rules (finite points and queries) are left to the handler that reads them;
//! - [`error`]: one [`ErrorCode`] per broken rule, with the [`Field`] it is in.
//!
//! `PROTOCOL.md` next to this crate documents the layout byte by byte, for C, C++ and Python
//! clients.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

pub mod error;
pub mod header;
pub mod layout;
pub mod validate;

pub use error::{ErrorCode, Field, Violation};
pub use header::{
    Direction, FLAG_COARSE_TO_FINE, FLAG_CYCLE, MAGIC, PROTOCOL_VERSION, PixelFormat, QueryMode,
    RequestHeader, ResponseHeader, SECTION_ALIGN, Section, Status,
};
pub use layout::{QueryShape, RequestLayout, SideShape, layout_request};
pub use validate::{
    ImageView, Limits, Options, Queries, Side, ValidRequest, first_non_finite, validate_request,
};
