//! One error code per rule a request can break, and the field it was found in.
//!
//! The code says *what* is wrong, the [`Field`] *where*, and the response's `error_detail` the
//! offending value. Codes are stable wire values: never renumber, only append.

use core::fmt;

/// What is wrong with a request (or, for the last few, why a valid one failed).
///
/// `#[non_exhaustive]`: codes are only ever appended, so a `match` outside this crate needs
/// a wildcard arm (and [`ErrorCode::from_u32`] returns `None` for a code this version does
/// not know).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
#[non_exhaustive]
pub enum ErrorCode {
    /// `magic` is not `"UCRN"` (not our protocol, or the other byte order).
    BadMagic = 1,
    /// `version` is not one the server speaks. Detail: the version.
    UnsupportedVersion = 2,
    /// `direction` is not 0–3. Detail: the value.
    UnknownDirection = 3,
    /// `query_mode` is not 0–1. Detail: the value.
    UnknownQueryMode = 4,
    /// A reserved `flags` bit is set. Detail: the flags.
    ReservedFlags = 5,
    /// An image side's format is not RGB8, or a cloud side's is not `None`. Detail: the value.
    UnsupportedPixelFormat = 6,
    /// An image side has a zero width or height. Detail: the zero dimension's other value.
    ZeroImageSize = 7,
    /// An image side is wider or taller than the server allows. Detail: the dimension.
    ImageTooLarge = 8,
    /// A field that the direction does not use is non-zero (image size on a cloud side,
    /// points on an image side, a section that must be absent). Detail: the value.
    UnexpectedField = 9,
    /// A section ends past the end of the payload (or its end overflows). Detail: its offset.
    SectionOutOfBounds = 10,
    /// An `f32` section does not start on a 4-byte boundary. Detail: its offset.
    SectionMisaligned = 11,
    /// A section's length is not what its sizes or counts imply. Detail: its length.
    SectionLengthMismatch = 12,
    /// Two sections share bytes. Detail: the offset of the later one.
    SectionsOverlap = 13,
    /// A cloud side has no points.
    NoPoints = 14,
    /// A cloud side has more points than the server allows. Detail: the count.
    TooManyPoints = 15,
    /// Explicit mode with no queries, or a grid that yields none.
    NoQueries = 16,
    /// More queries (explicit or from the grid) than the server allows. Detail: the count.
    TooManyQueries = 17,
    /// Grid mode with step 0, or a step given in explicit mode. Detail: the step.
    BadGridStep = 18,
    /// Grid mode with a non-zero `query_count`. Detail: the count.
    QueriesWithGrid = 19,
    /// A point coordinate is NaN or infinite. Detail: the index of the float.
    NonFinitePoint = 20,
    /// A query coordinate is NaN or infinite. Detail: the index of the float.
    NonFiniteQuery = 21,
    /// A pixel query lies outside `[0, W] × [0, H]` (see [`crate::rules`]). Detail: the
    /// query's index.
    QueryOutsideImage = 22,
    /// The payload is larger than the server allows. Detail: its length.
    PayloadTooLarge = 23,
    /// The model refused a valid request (the log line says why).
    ModelFailed = 24,
    /// The answer would not fit the server's response buffer. Detail: its length in floats.
    ResponseTooLarge = 25,
    /// A pipeline option is out of range: a flag the direction does not have, both mode
    /// flags at once, or a negative / non-finite `cycle_radius` or `voxel_size`.
    /// Detail: the flags, or the float's bits.
    BadOption = 26,
}

impl ErrorCode {
    /// Every code, in wire order.
    pub const ALL: [Self; 26] = [
        Self::BadMagic,
        Self::UnsupportedVersion,
        Self::UnknownDirection,
        Self::UnknownQueryMode,
        Self::ReservedFlags,
        Self::UnsupportedPixelFormat,
        Self::ZeroImageSize,
        Self::ImageTooLarge,
        Self::UnexpectedField,
        Self::SectionOutOfBounds,
        Self::SectionMisaligned,
        Self::SectionLengthMismatch,
        Self::SectionsOverlap,
        Self::NoPoints,
        Self::TooManyPoints,
        Self::NoQueries,
        Self::TooManyQueries,
        Self::BadGridStep,
        Self::QueriesWithGrid,
        Self::NonFinitePoint,
        Self::NonFiniteQuery,
        Self::QueryOutsideImage,
        Self::PayloadTooLarge,
        Self::ModelFailed,
        Self::ResponseTooLarge,
        Self::BadOption,
    ];

    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        Self::ALL
            .get(usize::try_from(value.checked_sub(1)?).ok()?)
            .copied()
    }

    /// A short snake-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::BadMagic => "bad_magic",
            Self::UnsupportedVersion => "unsupported_version",
            Self::UnknownDirection => "unknown_direction",
            Self::UnknownQueryMode => "unknown_query_mode",
            Self::ReservedFlags => "reserved_flags",
            Self::UnsupportedPixelFormat => "unsupported_pixel_format",
            Self::ZeroImageSize => "zero_image_size",
            Self::ImageTooLarge => "image_too_large",
            Self::UnexpectedField => "unexpected_field",
            Self::SectionOutOfBounds => "section_out_of_bounds",
            Self::SectionMisaligned => "section_misaligned",
            Self::SectionLengthMismatch => "section_length_mismatch",
            Self::SectionsOverlap => "sections_overlap",
            Self::NoPoints => "no_points",
            Self::TooManyPoints => "too_many_points",
            Self::NoQueries => "no_queries",
            Self::TooManyQueries => "too_many_queries",
            Self::BadGridStep => "bad_grid_step",
            Self::QueriesWithGrid => "queries_with_grid",
            Self::NonFinitePoint => "non_finite_point",
            Self::NonFiniteQuery => "non_finite_query",
            Self::QueryOutsideImage => "query_outside_image",
            Self::PayloadTooLarge => "payload_too_large",
            Self::ModelFailed => "model_failed",
            Self::ResponseTooLarge => "response_too_large",
            Self::BadOption => "bad_option",
        }
    }
}

/// Which part of the request an error is about. `#[non_exhaustive]`, like [`ErrorCode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
#[non_exhaustive]
pub enum Field {
    /// The header as a whole (magic, version, direction, mode, flags).
    Header = 1,
    /// The whole payload (its length).
    Payload = 2,
    /// The source image (size, format, section).
    SourceImage = 3,
    /// The target image.
    TargetImage = 4,
    /// The source points (count, section, values).
    SourcePoints = 5,
    /// The target points.
    TargetPoints = 6,
    /// The queries (mode, count, step, section, values).
    Queries = 7,
    /// The response (its size, or the model's answer).
    Response = 8,
}

impl Field {
    /// Every field, in wire order.
    pub const ALL: [Self; 8] = [
        Self::Header,
        Self::Payload,
        Self::SourceImage,
        Self::TargetImage,
        Self::SourcePoints,
        Self::TargetPoints,
        Self::Queries,
        Self::Response,
    ];

    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        Self::ALL
            .get(usize::try_from(value.checked_sub(1)?).ok()?)
            .copied()
    }

    /// A snake-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Header => "header",
            Self::Payload => "payload",
            Self::SourceImage => "source_image",
            Self::TargetImage => "target_image",
            Self::SourcePoints => "source_points",
            Self::TargetPoints => "target_points",
            Self::Queries => "queries",
            Self::Response => "response",
        }
    }
}

/// A broken rule: what, where, and the offending value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Violation {
    /// What is wrong.
    pub code: ErrorCode,
    /// Where.
    pub field: Field,
    /// The offending value (see each [`ErrorCode`]).
    pub detail: u64,
}

impl Violation {
    /// A violation of `code` in `field` with value `detail`.
    pub fn new(code: ErrorCode, field: Field, detail: impl TryInto<u64>) -> Self {
        Self {
            code,
            field,
            detail: detail.try_into().unwrap_or(u64::MAX),
        }
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} in {} (value {})",
            self.code.name(),
            self.field.name(),
            self.detail
        )
    }
}

impl core::error::Error for Violation {}
