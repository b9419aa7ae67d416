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
//! - [`error`]: one [`ErrorCode`] per broken rule, with the [`Field`] it is in;
//! - [`hash`]: the content hash a tagged input carries ([`FrameTag`], version 2), which the
//!   server checks before it answers from its feature cache ([`CacheOutcome`]);
//! - [`rules`]: where queries may lie, one rule per kind of query, and how a pixel query
//!   scales to the network image, shared with the model's pre-processing and the pipelines.
//!
//! # Example
//! The server's checks refuse a header that does not fit its payload, naming the rule.
//! ```
//! use unicorrn_protocol::{
//!     ErrorCode, Field, Limits, QueryShape, SideShape, layout_request, validate_request,
//! };
//!
//! let layout = layout_request(
//!     1,
//!     SideShape::Image { width: 64, height: 48 },
//!     SideShape::Image { width: 64, height: 48 },
//!     QueryShape::Grid { step: 8 },
//! )?;
//! let words = vec![0u64; layout.payload_len.div_ceil(8)];
//! let payload: &[u8] = &bytemuck::cast_slice(&words)[..layout.payload_len];
//! let request = validate_request(&layout.header, payload, &Limits::default())?;
//! assert_eq!(request.row_count, 8 * 6);
//!
//! // A payload one byte short: the target image section runs past its end.
//! let short = validate_request(&layout.header, &payload[..payload.len() - 1], &Limits::default());
//! let v = short.expect_err("too short");
//! assert_eq!((v.code, v.field), (ErrorCode::SectionOutOfBounds, Field::TargetImage));
//! # Ok::<(), unicorrn_protocol::Violation>(())
//! ```
//!
//! `PROTOCOL.md` next to this crate documents the layout byte by byte, for C, C++ and Python
//! clients.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

pub mod error;
pub mod hash;
pub mod header;
pub mod layout;
pub mod rules;
pub mod validate;

pub use error::{ErrorCode, Field, Violation};
pub use hash::{ContentHasher, blake2b_64, cloud_hash, image_hash};
pub use header::{
    CacheOutcome, Direction, FLAG_COARSE_TO_FINE, FLAG_CYCLE, FLAG_SOURCE_TAG, FLAG_TARGET_TAG,
    FrameTag, MAGIC, OLDEST_VERSION, PROTOCOL_VERSION, PixelFormat, QueryMode, RequestHeader,
    ResponseHeader, SECTION_ALIGN, Section, Status, TAGS_BYTES,
};
pub use layout::{QueryShape, RequestLayout, SideShape, layout_request, layout_tagged_request};
pub use rules::{
    grid_to_image, network_scale, pixel_query_inside, point_index_inside, point_query_valid,
};
pub use validate::{
    ImageView, Limits, Options, Queries, Side, ValidRequest, first_non_finite, validate_request,
};

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
