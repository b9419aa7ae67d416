//! The two `#[repr(C)]` headers and the enumerations stored in them.
//!
//! Every field is a fixed-width integer in the host's byte order (both ends share one
//! machine), laid out without padding; `PROTOCOL.md` gives the table of offsets. Enumerations
//! travel as `u32` and are decoded with `from_u32`, so an unknown value is an error code, never
//! undefined behaviour.

#[cfg(feature = "iceoryx2")]
use iceoryx2_bb_derive_macros::ZeroCopySend;
#[cfg(feature = "iceoryx2")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::error::Violation;

/// `"UCRN"` read as a little-endian `u32`: the first four bytes of every header.
pub const MAGIC: u32 = u32::from_le_bytes(*b"UCRN");

/// The version this crate speaks: 2 adds the frame tags (a per-input feature cache).
/// A server answers versions [`OLDEST_VERSION`] to this one, each as it was defined, and
/// any other with [`ErrorCode::UnsupportedVersion`](crate::ErrorCode::UnsupportedVersion).
pub const PROTOCOL_VERSION: u32 = 2;

/// The oldest version a server still answers: version-1 clients keep working unchanged.
pub const OLDEST_VERSION: u32 = 1;

/// `flags` bit (version 2): the source side carries a [`FrameTag`] in the payload's tag
/// block ([`TAGS_BYTES`] at offset 0).
pub const FLAG_SOURCE_TAG: u32 = 4;

/// `flags` bit (version 2): the target side carries a [`FrameTag`].
pub const FLAG_TARGET_TAG: u32 = 8;

/// Bytes of the tag block at the start of the payload, present when a tag flag is set:
/// the source's [`FrameTag`], then the target's (an untagged side's is zero).
pub const TAGS_BYTES: usize = 32;

/// A client's name for one input, so that a server may keep the input's encoding and skip
/// its backbone when the same input comes again.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct FrameTag {
    /// Chosen by the client (a camera frame number, an image index).
    pub frame_id: u64,
    /// The input's content hash ([`image_hash`](crate::image_hash),
    /// [`cloud_hash`](crate::cloud_hash)), which the server checks: a tag whose hash is not
    /// the content's is never answered from the cache.
    pub hash: u64,
}

impl FrameTag {
    /// The two tags of a tag block, `(source, target)`: little-endian `u64`s in the order
    /// source id, source hash, target id, target hash.
    pub fn read_block(block: &[u8; TAGS_BYTES]) -> (Self, Self) {
        let word = |i: usize| {
            let mut b = [0; 8];
            b.copy_from_slice(&block[i * 8..i * 8 + 8]);
            u64::from_le_bytes(b)
        };
        let tag = |i: usize| Self {
            frame_id: word(i),
            hash: word(i + 1),
        };
        (tag(0), tag(2))
    }

    /// The tag block of `(source, target)`; an absent tag is written as zeros.
    pub fn write_block(source: Option<Self>, target: Option<Self>) -> [u8; TAGS_BYTES] {
        let mut block = [0; TAGS_BYTES];
        let words = [source, target]
            .into_iter()
            .flat_map(|t| t.map_or([0, 0], |t| [t.frame_id, t.hash]));
        for (chunk, word) in block.chunks_exact_mut(8).zip(words) {
            chunk.copy_from_slice(&word.to_le_bytes());
        }
        block
    }
}

/// What the server's feature cache did with one input, reported per side in a version-2
/// `ok` answer (see [`ResponseHeader::cache`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum CacheOutcome {
    /// The side carried no tag (or the request is version 1).
    #[default]
    Untagged = 0,
    /// Answered from the cache: the side's backbone did not run.
    Hit = 1,
    /// Not in the cache, or kept there for other content: computed, and kept now.
    Miss = 2,
    /// The tag's hash is not the content's: computed, and not kept.
    HashMismatch = 3,
    /// Computed and not kept: the server has no cache, or the encoding is larger than it.
    NotKept = 4,
}

impl CacheOutcome {
    /// Every value, in wire order.
    pub const ALL: [Self; 5] = [
        Self::Untagged,
        Self::Hit,
        Self::Miss,
        Self::HashMismatch,
        Self::NotKept,
    ];

    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        Self::ALL.get(usize::try_from(value).ok()?).copied()
    }

    /// A snake-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Untagged => "untagged",
            Self::Hit => "hit",
            Self::Miss => "miss",
            Self::HashMismatch => "hash_mismatch",
            Self::NotKept => "not_kept",
        }
    }
}

/// `flags` bit: img2img in cycle mode (both ways, keep queries that come back), or pcd2pcd
/// with the cycle filter. Dropped queries come back as NaN rows.
pub const FLAG_CYCLE: u32 = 1;

/// `flags` bit: img2img coarse-to-fine (refined in crops of the full images).
pub const FLAG_COARSE_TO_FINE: u32 = 2;

/// Sections start at multiples of this many bytes (a cache line), which also keeps every
/// `f32` section 4-byte aligned.
pub const SECTION_ALIGN: usize = 64;

/// Where one section lives in the request payload: `offset` and `len` in bytes.
/// An absent section is all zeros.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("UnicorrnSectionV1")
)]
#[repr(C)]
pub struct Section {
    /// Byte offset from the start of the payload.
    pub offset: u64,
    /// Length in bytes.
    pub len: u64,
}

/// The request user header (184 bytes). Field-by-field layout: `PROTOCOL.md`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("UnicorrnRequestHeaderV1")
)]
#[repr(C)]
pub struct RequestHeader {
    /// Always [`MAGIC`].
    pub magic: u32,
    /// Always [`PROTOCOL_VERSION`].
    pub version: u32,
    /// Chosen by the client; echoed in the response so it can pair them.
    pub request_id: u64,
    /// A [`Direction`].
    pub direction: u32,
    /// A [`QueryMode`].
    pub query_mode: u32,
    /// Pipeline options: [`FLAG_CYCLE`], [`FLAG_COARSE_TO_FINE`]; other bits must be 0.
    pub flags: u32,
    /// [`QueryMode::Grid`] only: the grid step (pixels for an image source, every n-th point
    /// for a cloud source); 0 otherwise.
    pub grid_step: u32,
    /// Source image width in pixels (0 for a cloud source).
    pub source_width: u32,
    /// Source image height in pixels (0 for a cloud source).
    pub source_height: u32,
    /// Source [`PixelFormat`] (`None` for a cloud source).
    pub source_format: u32,
    /// Target image width in pixels (0 for a cloud target).
    pub target_width: u32,
    /// Target image height in pixels (0 for a cloud target).
    pub target_height: u32,
    /// Target [`PixelFormat`] (`None` for a cloud target).
    pub target_format: u32,
    /// Number of source points (0 for an image source).
    pub source_point_count: u32,
    /// Number of target points (0 for an image target).
    pub target_point_count: u32,
    /// Number of explicit queries ([`QueryMode::Explicit`]); 0 in grid mode.
    pub query_count: u32,
    /// How long the server may keep the request before starting it, in milliseconds;
    /// 0 means the server's default.
    pub deadline_ms: u32,
    /// [`FLAG_CYCLE`] only: the cycle radius (network pixels for img2img, source units for
    /// pcd2pcd); 0 means the official default (1 px, 0.02).
    pub cycle_radius: f32,
    /// Voxel size of the clouds' grid in their own units; 0 means the official 0.02.
    pub voxel_size: f32,
    /// Seed of the point encoder's serialization-order schedule (as `--seed` locally).
    pub seed: u64,
    /// Low 64 bits of the client's iceoryx2 listener id, to be woken when the response is
    /// sent; 0 together with `client_listener_hi` means "don't wake me, I poll".
    pub client_listener_lo: u64,
    /// High 64 bits of the client's listener id.
    pub client_listener_hi: u64,
    /// RGB8 bytes of the source image, row-major, no row padding.
    pub source_image: Section,
    /// RGB8 bytes of the target image.
    pub target_image: Section,
    /// `f32` `x, y, z` triples of the source cloud.
    pub source_points: Section,
    /// `f32` `x, y, z` triples of the target cloud.
    pub target_points: Section,
    /// `f32` queries: `x, y` pixels for an image source, `x, y, z` for a cloud source.
    pub queries: Section,
}

/// The response user header (72 bytes). Field-by-field layout: `PROTOCOL.md`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("UnicorrnResponseHeaderV1")
)]
#[repr(C)]
pub struct ResponseHeader {
    /// Always [`MAGIC`].
    pub magic: u32,
    /// Always [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The request's `request_id`.
    pub request_id: u64,
    /// A [`Status`].
    pub status: u32,
    /// An [`ErrorCode`](crate::ErrorCode) (0 unless the status is an error).
    pub error_code: u32,
    /// The offending value (a count, an offset, an index…), 0 when there is none.
    pub error_detail: u64,
    /// A [`Field`](crate::Field): where the error is (0 when there is none).
    pub error_field: u32,
    /// The request's [`Direction`].
    pub direction: u32,
    /// Number of rows in the payload (one per query).
    pub row_count: u32,
    /// 2 for an image source (pixels), 3 for a cloud source.
    pub source_dims: u32,
    /// 2 for an image target (pixels), 3 for a cloud target.
    pub target_dims: u32,
    /// `source_dims + target_dims + 1` floats per row: query, match, confidence.
    pub row_floats: u32,
    /// Microseconds between the server receiving the request and starting it.
    pub queue_us: u64,
    /// Microseconds spent in the handler.
    pub compute_us: u64,
}

/// Which kinds of input the two sides are. The wire value is the discriminant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Direction {
    /// Image to image.
    Img2Img = 0,
    /// Image to point cloud (locate a camera frame in a map cloud).
    Img2Pcd = 1,
    /// Point cloud to image.
    Pcd2Img = 2,
    /// Point cloud to point cloud (registration, loop closure).
    Pcd2Pcd = 3,
}

impl Direction {
    /// All directions, in wire order.
    pub const ALL: [Self; 4] = [Self::Img2Img, Self::Img2Pcd, Self::Pcd2Img, Self::Pcd2Pcd];

    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        Self::ALL.get(usize::try_from(value).ok()?).copied()
    }

    /// The direction with these sides (`true` = image).
    pub fn from_sides(source_is_image: bool, target_is_image: bool) -> Self {
        match (source_is_image, target_is_image) {
            (true, true) => Self::Img2Img,
            (true, false) => Self::Img2Pcd,
            (false, true) => Self::Pcd2Img,
            (false, false) => Self::Pcd2Pcd,
        }
    }

    /// `true` when the source is an image.
    pub fn source_is_image(self) -> bool {
        matches!(self, Self::Img2Img | Self::Img2Pcd)
    }

    /// `true` when the target is an image.
    pub fn target_is_image(self) -> bool {
        matches!(self, Self::Img2Img | Self::Pcd2Img)
    }

    /// Coordinates per query: 2 (pixels) or 3 (points).
    pub fn source_dims(self) -> usize {
        if self.source_is_image() { 2 } else { 3 }
    }

    /// Coordinates per match: 2 (pixels) or 3 (points).
    pub fn target_dims(self) -> usize {
        if self.target_is_image() { 2 } else { 3 }
    }

    /// Floats per response row: query, match, confidence.
    pub fn row_floats(self) -> usize {
        self.source_dims() + self.target_dims() + 1
    }

    /// `"img2img"`, `"img2pcd"`, `"pcd2img"` or `"pcd2pcd"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Img2Img => "img2img",
            Self::Img2Pcd => "img2pcd",
            Self::Pcd2Img => "pcd2img",
            Self::Pcd2Pcd => "pcd2pcd",
        }
    }
}

/// Where the queries come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum QueryMode {
    /// The `queries` section holds them.
    Explicit = 0,
    /// The server lays a grid over the source: every `grid_step` pixels from the top-left
    /// corner, row-major (`(W / step) · (H / step)` queries), or every `grid_step`-th point.
    Grid = 1,
}

impl QueryMode {
    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Explicit),
            1 => Some(Self::Grid),
            _ => None,
        }
    }
}

/// How an image's bytes are laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PixelFormat {
    /// No image on this side (it is a cloud).
    None = 0,
    /// 3 bytes per pixel, R G B, row-major, no padding: what a camera driver decodes to.
    Rgb8 = 1,
}

impl PixelFormat {
    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::None),
            1 => Some(Self::Rgb8),
            _ => None,
        }
    }
}

/// What happened to a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Status {
    /// The payload holds `row_count` rows.
    Ok = 0,
    /// The request broke a rule; `error_code`, `error_field` and `error_detail` say which.
    Invalid = 1,
    /// The server's queue was full; nothing was done, send again later.
    Busy = 2,
    /// The request waited longer than its deadline before the server reached it.
    DeadlineExceeded = 3,
    /// The request was valid but the model refused it (see `error_code`).
    Failed = 4,
    /// The server is shutting down and dropped the request unprocessed.
    ShuttingDown = 5,
}

impl Status {
    /// Decodes a wire value.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Ok),
            1 => Some(Self::Invalid),
            2 => Some(Self::Busy),
            3 => Some(Self::DeadlineExceeded),
            4 => Some(Self::Failed),
            5 => Some(Self::ShuttingDown),
            _ => None,
        }
    }

    /// A lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Invalid => "invalid",
            Self::Busy => "busy",
            Self::DeadlineExceeded => "deadline_exceeded",
            Self::Failed => "failed",
            Self::ShuttingDown => "shutting_down",
        }
    }
}

impl RequestHeader {
    /// A header with the magic and version set and everything else zero.
    pub fn new(request_id: u64, direction: Direction) -> Self {
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            request_id,
            direction: direction as u32,
            ..Self::default()
        }
    }

    /// The client listener id as one `u128`.
    pub fn client_listener(&self) -> u128 {
        (u128::from(self.client_listener_hi) << 64) | u128::from(self.client_listener_lo)
    }

    /// Stores a client listener id.
    pub fn set_client_listener(&mut self, id: u128) {
        // Truncation is the point: the id is split into its two halves.
        self.client_listener_lo = (id & u128::from(u64::MAX)) as u64;
        self.client_listener_hi = (id >> 64) as u64;
    }

    /// Bytes of the header: `PROTOCOL.md`'s layout, no padding.
    pub const BYTES: usize = 184;

    /// The header stored little-endian in `bytes` at `PROTOCOL.md`'s offsets (those of this
    /// `repr(C)` struct), as a client without this crate writes it: for readers of raw bytes
    /// (the fuzz target, its replay test). Every bit pattern is a header; whether it is a
    /// valid request is [`validate_request`](crate::validate_request)'s question.
    pub fn from_le_bytes(bytes: &[u8; Self::BYTES]) -> Self {
        let u32_at = |at: usize| {
            let mut b = [0; 4];
            b.copy_from_slice(&bytes[at..at + 4]);
            u32::from_le_bytes(b)
        };
        let u64_at = |at: usize| {
            let mut b = [0; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            u64::from_le_bytes(b)
        };
        let section = |at: usize| Section {
            offset: u64_at(at),
            len: u64_at(at + 8),
        };
        Self {
            magic: u32_at(0),
            version: u32_at(4),
            request_id: u64_at(8),
            direction: u32_at(16),
            query_mode: u32_at(20),
            flags: u32_at(24),
            grid_step: u32_at(28),
            source_width: u32_at(32),
            source_height: u32_at(36),
            source_format: u32_at(40),
            target_width: u32_at(44),
            target_height: u32_at(48),
            target_format: u32_at(52),
            source_point_count: u32_at(56),
            target_point_count: u32_at(60),
            query_count: u32_at(64),
            deadline_ms: u32_at(68),
            cycle_radius: f32::from_bits(u32_at(72)),
            voxel_size: f32::from_bits(u32_at(76)),
            seed: u64_at(80),
            client_listener_lo: u64_at(88),
            client_listener_hi: u64_at(96),
            source_image: section(104),
            target_image: section(120),
            source_points: section(136),
            target_points: section(152),
            queries: section(168),
        }
    }
}

impl ResponseHeader {
    /// The cache report of a version-2 `ok` answer, `(source, target)`: its `error_detail`
    /// carries it (bits 0–7 the source's [`CacheOutcome`], bits 8–15 the target's). Any
    /// other answer reports `(Untagged, Untagged)`; an unknown value reads as `Untagged`.
    pub fn cache(&self) -> (CacheOutcome, CacheOutcome) {
        if self.version < 2 || self.status != Status::Ok as u32 {
            return (CacheOutcome::Untagged, CacheOutcome::Untagged);
        }
        let outcome = |shift: u32| {
            // Masked to 8 bits: the cast cannot truncate.
            CacheOutcome::from_u32(((self.error_detail >> shift) & 0xff) as u32).unwrap_or_default()
        };
        (outcome(0), outcome(8))
    }

    /// Writes the cache report of an `ok` answer (see [`cache`](Self::cache)).
    pub fn set_cache(&mut self, source: CacheOutcome, target: CacheOutcome) {
        self.error_detail = u64::from(source as u32) | (u64::from(target as u32) << 8);
    }

    /// A success header for `rows` rows of `direction`.
    pub fn ok(request_id: u64, direction: Direction, rows: u32) -> Self {
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            request_id,
            status: Status::Ok as u32,
            direction: direction as u32,
            row_count: rows,
            // At most 7: the casts cannot truncate.
            source_dims: direction.source_dims() as u32,
            target_dims: direction.target_dims() as u32,
            row_floats: direction.row_floats() as u32,
            ..Self::default()
        }
    }

    /// A header with no rows and a non-`Ok` status (`error` is `None` for `Busy`,
    /// `DeadlineExceeded` and `ShuttingDown`). `direction` is copied raw: it may be the
    /// unknown value that caused the error.
    pub fn refusal(
        request_id: u64,
        direction: u32,
        status: Status,
        error: Option<Violation>,
    ) -> Self {
        let (code, field, detail) =
            error.map_or((0, 0, 0), |v| (v.code as u32, v.field as u32, v.detail));
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            request_id,
            status: status as u32,
            error_code: code,
            error_detail: detail,
            error_field: field,
            direction,
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use core::mem::{offset_of, size_of};

    use super::*;

    /// The offsets `from_le_bytes` reads are the struct's own, so the wire layout and the
    /// shared-memory layout are one.
    #[test]
    fn from_le_bytes_reads_the_struct_layout() {
        assert_eq!(size_of::<RequestHeader>(), RequestHeader::BYTES);
        let fields = [
            (offset_of!(RequestHeader, magic), 0),
            (offset_of!(RequestHeader, request_id), 8),
            (offset_of!(RequestHeader, deadline_ms), 68),
            (offset_of!(RequestHeader, cycle_radius), 72),
            (offset_of!(RequestHeader, seed), 80),
            (offset_of!(RequestHeader, client_listener_hi), 96),
            (offset_of!(RequestHeader, source_image), 104),
            (offset_of!(RequestHeader, queries), 168),
        ];
        for (struct_offset, wire_offset) in fields {
            assert_eq!(struct_offset, wire_offset);
        }
        // Byte `i` holds `i`: each field reads its own bytes, little-endian.
        let mut bytes = [0u8; RequestHeader::BYTES];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = i as u8;
        }
        let h = RequestHeader::from_le_bytes(&bytes);
        assert_eq!(h.magic, u32::from_le_bytes([0, 1, 2, 3]));
        assert_eq!(
            h.request_id,
            u64::from_le_bytes([8, 9, 10, 11, 12, 13, 14, 15])
        );
        assert_eq!(h.deadline_ms, u32::from_le_bytes([68, 69, 70, 71]));
        assert_eq!(
            h.cycle_radius.to_bits(),
            u32::from_le_bytes([72, 73, 74, 75])
        );
        assert_eq!(h.voxel_size.to_bits(), u32::from_le_bytes([76, 77, 78, 79]));
        assert_eq!(
            h.queries.offset,
            u64::from_le_bytes([168, 169, 170, 171, 172, 173, 174, 175])
        );
        assert_eq!(
            h.queries.len,
            u64::from_le_bytes([176, 177, 178, 179, 180, 181, 182, 183])
        );
        assert_eq!(
            h.source_image.offset,
            u64::from_le_bytes([104, 105, 106, 107, 108, 109, 110, 111])
        );
    }
}
