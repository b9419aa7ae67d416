//! One error code per rule a request can break, and the field it was found in.
//!
//! The code says *what* is wrong, the [`Field`] *where*, and the response's `error_detail` the
//! offending value. Codes are stable wire values: never renumber, only append.

use core::fmt;

/// Declares a wire enum once: each variant with its stable `u32` value and the snake_case
/// name the protocol documents, and from that `ALL` (in wire order), `from_u32` and `name`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $enum:ident {
            $($(#[$variant_meta:meta])* $variant:ident = $value:literal => $name:literal,)+
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u32)]
        #[non_exhaustive]
        pub enum $enum {
            $($(#[$variant_meta])* $variant = $value,)+
        }

        impl $enum {
            /// Every value, in wire order.
            pub const ALL: [Self; [$($value),+].len()] = [$(Self::$variant),+];

            /// Decodes a wire value.
            pub fn from_u32(value: u32) -> Option<Self> {
                Self::ALL.into_iter().find(|v| *v as u32 == value)
            }

            /// A snake-case name for logs and JSON, as `PROTOCOL.md` lists them.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)+
                }
            }
        }
    };
}

wire_enum! {
    /// What is wrong with a request (or, for the last few, why a valid one failed).
    ///
    /// `#[non_exhaustive]`: codes are only ever appended, so a `match` outside this crate needs
    /// a wildcard arm (and [`ErrorCode::from_u32`] returns `None` for a code this version does
    /// not know).
    pub enum ErrorCode {
        /// `magic` is not `"UCRN"` (not our protocol, or the other byte order).
        BadMagic = 1 => "bad_magic",
        /// `version` is not one the server speaks. Detail: the version.
        UnsupportedVersion = 2 => "unsupported_version",
        /// `direction` is not 0–3. Detail: the value.
        UnknownDirection = 3 => "unknown_direction",
        /// `query_mode` is not 0–1. Detail: the value.
        UnknownQueryMode = 4 => "unknown_query_mode",
        /// A reserved `flags` bit is set. Detail: the flags.
        ReservedFlags = 5 => "reserved_flags",
        /// An image side's format is not RGB8, or a cloud side's is not `None`. Detail: the value.
        UnsupportedPixelFormat = 6 => "unsupported_pixel_format",
        /// An image side has a zero width or height. Detail: the zero dimension's other value.
        ZeroImageSize = 7 => "zero_image_size",
        /// An image side is wider or taller than the server allows. Detail: the dimension.
        ImageTooLarge = 8 => "image_too_large",
        /// A field that the direction does not use is non-zero (image size on a cloud side,
        /// points on an image side, a section that must be absent). Detail: the value.
        UnexpectedField = 9 => "unexpected_field",
        /// A section ends past the end of the payload (or its end overflows). Detail: its offset.
        SectionOutOfBounds = 10 => "section_out_of_bounds",
        /// An `f32` section does not start on a 4-byte boundary. Detail: its offset.
        SectionMisaligned = 11 => "section_misaligned",
        /// A section's length is not what its sizes or counts imply. Detail: its length.
        SectionLengthMismatch = 12 => "section_length_mismatch",
        /// Two sections share bytes. Detail: the offset of the later one.
        SectionsOverlap = 13 => "sections_overlap",
        /// A cloud side has no points.
        NoPoints = 14 => "no_points",
        /// A cloud side has more points than the server allows. Detail: the count.
        TooManyPoints = 15 => "too_many_points",
        /// Explicit mode with no queries, or a grid that yields none.
        NoQueries = 16 => "no_queries",
        /// More queries (explicit or from the grid) than the server allows. Detail: the count.
        TooManyQueries = 17 => "too_many_queries",
        /// Grid mode with step 0, or a step given in explicit mode. Detail: the step.
        BadGridStep = 18 => "bad_grid_step",
        /// Grid mode with a non-zero `query_count`. Detail: the count.
        QueriesWithGrid = 19 => "queries_with_grid",
        /// A point coordinate is NaN or infinite. Detail: the index of the float.
        NonFinitePoint = 20 => "non_finite_point",
        /// A query coordinate is NaN or infinite. Detail: the index of the float.
        NonFiniteQuery = 21 => "non_finite_query",
        /// A pixel query lies outside `[0, W] × [0, H]` (see [`crate::rules`]). Detail: the
        /// query's index.
        QueryOutsideImage = 22 => "query_outside_image",
        /// The payload is larger than the server allows. Detail: its length.
        PayloadTooLarge = 23 => "payload_too_large",
        /// The model refused a valid request (the log line says why).
        ModelFailed = 24 => "model_failed",
        /// The answer would not fit the server's response buffer. Detail: its length in floats.
        ResponseTooLarge = 25 => "response_too_large",
        /// A pipeline option is out of range: a flag the direction does not have, both mode
        /// flags at once, or a negative / non-finite `cycle_radius` or `voxel_size`.
        /// Detail: the flags, or the float's bits.
        BadOption = 26 => "bad_option",
    }
}

wire_enum! {
    /// Which part of the request an error is about. `#[non_exhaustive]`, like [`ErrorCode`].
    pub enum Field {
        /// The header as a whole (magic, version, direction, mode, flags).
        Header = 1 => "header",
        /// The whole payload (its length).
        Payload = 2 => "payload",
        /// The source image (size, format, section).
        SourceImage = 3 => "source_image",
        /// The target image.
        TargetImage = 4 => "target_image",
        /// The source points (count, section, values).
        SourcePoints = 5 => "source_points",
        /// The target points.
        TargetPoints = 6 => "target_points",
        /// The queries (mode, count, step, section, values).
        Queries = 7 => "queries",
        /// The response (its size, or the model's answer).
        Response = 8 => "response",
        /// The tag block of a tagged request (version 2): the first [`TAGS_BYTES`] of the
        /// payload.
        ///
        /// [`TAGS_BYTES`]: crate::TAGS_BYTES
        Tags = 9 => "tags",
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
