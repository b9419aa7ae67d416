//! The client's half: from the shapes of the inputs to a filled-in header and the payload
//! length, with every section at a [`SECTION_ALIGN`]-byte offset in the order source,
//! target, queries (after the tag block, when a side is tagged).

use crate::error::{ErrorCode, Field, Violation};
use crate::header::{
    Direction, FLAG_SOURCE_TAG, FLAG_TARGET_TAG, PixelFormat, QueryMode, RequestHeader,
    SECTION_ALIGN, Section, TAGS_BYTES,
};

/// The shape of one side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SideShape {
    /// An RGB8 image of this size.
    Image {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// A cloud of this many points.
    Cloud {
        /// Number of `x, y, z` points.
        points: u32,
    },
}

impl SideShape {
    fn is_image(self) -> bool {
        matches!(self, Self::Image { .. })
    }

    fn bytes(self) -> u64 {
        match self {
            Self::Image { width, height } => u64::from(width) * u64::from(height) * 3,
            Self::Cloud { points } => u64::from(points) * 12,
        }
    }
}

/// How the queries are given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueryShape {
    /// This many queries follow in the payload.
    Explicit {
        /// Number of queries.
        count: u32,
    },
    /// The server lays a grid with this step over the source.
    Grid {
        /// Grid step.
        step: u32,
    },
}

/// A request's header and the length its payload must have.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RequestLayout {
    /// The header, sections filled in; set `deadline_ms` and the listener id as needed.
    pub header: RequestHeader,
    /// Bytes to loan for the payload.
    pub payload_len: usize,
}

/// Lays out a request for these shapes. Sizes are not checked against any server's limits
/// (the server does that); only arithmetic overflow is an error.
///
/// # Errors
/// [`ErrorCode::PayloadTooLarge`] when the payload length does not fit `usize`.
pub fn layout_request(
    request_id: u64,
    source: SideShape,
    target: SideShape,
    queries: QueryShape,
) -> Result<RequestLayout, Violation> {
    layout_tagged_request(request_id, source, target, queries, [false, false])
}

/// [`layout_request`] with the sides named in `tagged` (source, target) carrying a
/// [`FrameTag`](crate::FrameTag): their flags are set and the payload starts with the
/// [`TAGS_BYTES`] tag block (write it with
/// [`FrameTag::write_block`](crate::FrameTag::write_block)), the sections after it.
///
/// # Errors
/// As [`layout_request`].
pub fn layout_tagged_request(
    request_id: u64,
    source: SideShape,
    target: SideShape,
    queries: QueryShape,
    tagged: [bool; 2],
) -> Result<RequestLayout, Violation> {
    let direction = Direction::from_sides(source.is_image(), target.is_image());
    let mut h = RequestHeader::new(request_id, direction);
    let too_large = || Violation::new(ErrorCode::PayloadTooLarge, Field::Payload, u64::MAX);
    let mut cursor = 0u64;
    if tagged[0] {
        h.flags |= FLAG_SOURCE_TAG;
    }
    if tagged[1] {
        h.flags |= FLAG_TARGET_TAG;
    }
    if tagged.contains(&true) {
        cursor = TAGS_BYTES as u64;
    }
    let mut place = |len: u64| -> Result<Section, Violation> {
        if len == 0 {
            return Ok(Section::default());
        }
        let offset = cursor.next_multiple_of(SECTION_ALIGN as u64);
        cursor = offset.checked_add(len).ok_or_else(too_large)?;
        Ok(Section { offset, len })
    };

    match source {
        SideShape::Image { width, height } => {
            (h.source_width, h.source_height) = (width, height);
            h.source_format = PixelFormat::Rgb8 as u32;
            h.source_image = place(source.bytes())?;
        }
        SideShape::Cloud { points } => {
            h.source_point_count = points;
            h.source_points = place(source.bytes())?;
        }
    }
    match target {
        SideShape::Image { width, height } => {
            (h.target_width, h.target_height) = (width, height);
            h.target_format = PixelFormat::Rgb8 as u32;
            h.target_image = place(target.bytes())?;
        }
        SideShape::Cloud { points } => {
            h.target_point_count = points;
            h.target_points = place(target.bytes())?;
        }
    }
    match queries {
        QueryShape::Explicit { count } => {
            h.query_mode = QueryMode::Explicit as u32;
            h.query_count = count;
            let bytes = u64::from(count) * direction.source_dims() as u64 * 4;
            h.queries = place(bytes)?;
        }
        QueryShape::Grid { step } => {
            h.query_mode = QueryMode::Grid as u32;
            h.grid_step = step;
        }
    }
    let payload_len = usize::try_from(cursor).map_err(|_| too_large())?;
    Ok(RequestLayout {
        header: h,
        payload_len,
    })
}
