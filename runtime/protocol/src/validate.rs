//! Checking a request header against its payload and the server's limits, and handing out the
//! sections as borrowed slices of the payload.
//!
//! Two stages, so that answering costs no pass over the data of its own:
//!
//! - [`validate_request`] is *structural*: every count, offset, length, size, alignment,
//!   overlap, limit and version, everything that decides what may be read. It reads the header
//!   and, for a tagged request, the 32-byte tag block; never the data, so its cost does not
//!   grow with the request.
//! - the *value* rules (finite points, finite queries, pixel queries inside the image) are
//!   checked by the handler where it reads the data anyway: [`first_non_finite`],
//!   [`ValidRequest::check_queries`], or all of them at once with
//!   [`ValidRequest::check_values`]. Their codes are the same.
//!
//! The checks run in the order `PROTOCOL.md` lists them; the first broken rule is reported.
//! All arithmetic is done in `u128`, so no count, offset or length can overflow it.

use crate::error::{ErrorCode, Field, Violation};
use crate::header::{
    Direction, FLAG_COARSE_TO_FINE, FLAG_CYCLE, FLAG_SOURCE_TAG, FLAG_TARGET_TAG, FrameTag,
    OLDEST_VERSION, PixelFormat, QueryMode, RequestHeader, Section, TAGS_BYTES,
};
use crate::rules::{grid_to_image, pixel_query_inside, point_index_inside};
use crate::{MAGIC, PROTOCOL_VERSION};

/// What a server accepts. Requests past any of these are refused with their own code.
///
/// Start from [`Limits::default`] and assign the fields to change. `#[non_exhaustive]`, so
/// that limits can be added: not constructible as a literal outside this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct Limits {
    /// Largest payload in bytes.
    pub max_payload_bytes: u64,
    /// Largest image width or height in pixels.
    pub max_image_side: u32,
    /// Most points per cloud.
    pub max_points: u32,
    /// Most queries per request (explicit or from a grid).
    pub max_queries: u32,
}

impl Default for Limits {
    /// 64 MiB payloads (two 4K RGB frames, or a 5 M-point map), 8192-pixel sides,
    /// 4 M points per cloud, 65 536 queries.
    fn default() -> Self {
        Self {
            max_payload_bytes: 64 << 20,
            max_image_side: 8192,
            max_points: 4 << 20,
            max_queries: 1 << 16,
        }
    }
}

impl Limits {
    /// Floats in the largest response these limits allow.
    pub fn max_response_floats(&self) -> usize {
        // row_floats is at most 7; max_queries fits usize on every target we build for.
        (self.max_queries as usize).saturating_mul(7)
    }
}

/// An RGB8 image borrowed from the payload.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageView<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 3` bytes, row-major RGB.
    pub rgb: &'a [u8],
}

/// One side of a validated request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Side<'a> {
    /// An image.
    Image(ImageView<'a>),
    /// A cloud: `x, y, z` triples, not yet checked finite (see [`first_non_finite`]).
    Cloud(&'a [f32]),
}

impl Side<'_> {
    /// Number of pixels or points.
    pub fn len(&self) -> usize {
        match self {
            Side::Image(image) => image.rgb.len() / 3,
            Side::Cloud(points) => points.len() / 3,
        }
    }

    /// `true` for an image or cloud with nothing in it (never after validation).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Where the queries of a validated request come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Queries<'a> {
    /// Given by the client: 2 floats (pixels) or 3 (points) per query, not yet checked
    /// finite or inside the image (see [`ValidRequest::check_queries`]).
    Explicit(&'a [f32]),
    /// A grid over the source with this step.
    Grid {
        /// Pixels between grid points, or points between picked points.
        step: u32,
    },
    /// img2img cycle mode on a grid, at a server that knows its network image size: the
    /// official grid laid on the network image, as the local `match --mode cycle` lays it
    /// (see [`ValidRequest::on_network_grid`]).
    NetworkGrid {
        /// Network pixels between grid points.
        step: u32,
        /// The network image's width in pixels.
        width: u32,
        /// The network image's height in pixels.
        height: u32,
    },
}

/// A request that passed every check: its sections borrowed straight from the payload.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidRequest<'a> {
    /// The client's id for it.
    pub request_id: u64,
    /// The protocol version it was written in (answered in the same).
    pub version: u32,
    /// The source's frame tag (version 2), not yet checked against its content.
    pub source_tag: Option<FrameTag>,
    /// The target's frame tag.
    pub target_tag: Option<FrameTag>,
    /// Which kinds the sides are.
    pub direction: Direction,
    /// The source side.
    pub source: Side<'a>,
    /// The target side.
    pub target: Side<'a>,
    /// The queries.
    pub queries: Queries<'a>,
    /// Number of queries, hence response rows.
    pub row_count: usize,
    /// The client's deadline in milliseconds (0: the server's default).
    pub deadline_ms: u32,
    /// The pipeline options.
    pub options: Options,
}

/// How the server's pipeline should run, from `flags`, `cycle_radius`, `voxel_size`, `seed`.
/// Made by [`validate_request`]; `#[non_exhaustive]`, so that options can be added.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct Options {
    /// [`FLAG_CYCLE`]: the cycle radius (0: the official default).
    pub cycle: Option<f32>,
    /// [`FLAG_COARSE_TO_FINE`].
    pub coarse_to_fine: bool,
    /// The clouds' voxel size (0: the official 0.02).
    pub voxel_size: f32,
    /// The serialization-order seed.
    pub seed: u64,
}

/// The flags valid for the direction, at most one mode, and finite non-negative floats.
fn check_options(h: &RequestHeader, direction: Direction) -> Result<Options, Violation> {
    let bad = |detail: u64| Err(Violation::new(ErrorCode::BadOption, Field::Header, detail));
    let cycle = h.flags & FLAG_CYCLE != 0;
    let coarse_to_fine = h.flags & FLAG_COARSE_TO_FINE != 0;
    let allowed = match direction {
        Direction::Img2Img => !(cycle && coarse_to_fine),
        Direction::Pcd2Pcd => !coarse_to_fine,
        Direction::Img2Pcd | Direction::Pcd2Img => !cycle && !coarse_to_fine,
    };
    if !allowed {
        return bad(h.flags.into());
    }
    for value in [h.cycle_radius, h.voxel_size] {
        if !value.is_finite() || value < 0.0 {
            return bad(value.to_bits().into());
        }
    }
    if !cycle && h.cycle_radius != 0.0 {
        return bad(h.cycle_radius.to_bits().into());
    }
    Ok(Options {
        cycle: cycle.then_some(h.cycle_radius),
        coarse_to_fine,
        voxel_size: h.voxel_size,
        seed: h.seed,
    })
}

impl ValidRequest<'_> {
    /// Floats in the response payload: `row_count · row_floats`.
    pub fn response_floats(&self) -> usize {
        self.row_count * self.direction.row_floats()
    }

    /// Writes query `i` (2 or 3 coordinates) into `out`, whether explicit or from the grid.
    /// Returns `None` when `i` is past the last query or `out` is too short.
    pub fn query(&self, i: usize, out: &mut [f32]) -> Option<()> {
        let dims = self.direction.source_dims();
        let out = out.get_mut(..dims)?;
        if i >= self.row_count {
            return None;
        }
        match (self.queries, self.source) {
            (Queries::Explicit(q), _) => out.copy_from_slice(q.get(i * dims..(i + 1) * dims)?),
            (Queries::Grid { step }, Side::Image(image)) => {
                let columns = (image.width / step) as usize;
                let (row, column) = (i / columns, i % columns);
                // Grid coordinates are at most 8192: exact in f32.
                out[0] = (column * step as usize) as f32;
                out[1] = (row * step as usize) as f32;
            }
            (Queries::Grid { step }, Side::Cloud(points)) => {
                let p = i.checked_mul(step as usize)?;
                if !point_index_inside(p, points.len() / 3) {
                    return None;
                }
                out.copy_from_slice(points.get(p * 3..p * 3 + 3)?);
            }
            (
                Queries::NetworkGrid {
                    step,
                    width,
                    height,
                },
                Side::Image(image),
            ) => {
                let columns = (width / step) as usize;
                let (row, column) = (i / columns, i % columns);
                // Network pixels mapped back onto the source image by the official cycle
                // rule, as the model's `upscale_int_queries` maps them.
                let back = |q: usize, image: u32, network: u32| {
                    // On the network grid: `q ≤ network`, which fits i32.
                    grid_to_image(q as i32, image as usize, network as usize) as f32
                };
                out[0] = back(column * step as usize, image.width, width);
                out[1] = back(row * step as usize, image.height, height);
            }
            (Queries::NetworkGrid { .. }, Side::Cloud(_)) => return None,
        }
        Some(())
    }

    /// img2img cycle mode in grid mode: lays the grid on the server's network image
    /// (`width × height`) instead of the source image, as the local `match --mode cycle`
    /// does, and recounts the rows. Any other request is returned unchanged.
    ///
    /// # Errors
    /// [`ErrorCode::NoQueries`] when the step is coarser than the network image,
    /// [`ErrorCode::TooManyQueries`] past `limits`.
    pub fn on_network_grid(
        self,
        (width, height): (u32, u32),
        limits: &Limits,
    ) -> Result<Self, Violation> {
        let Queries::Grid { step } = self.queries else {
            return Ok(self);
        };
        if self.direction != Direction::Img2Img || self.options.cycle.is_none() {
            return Ok(self);
        }
        // The step is ≥ 1 (validated).
        let count = u64::from(width / step) * u64::from(height / step);
        if count == 0 {
            let v = Violation::new(ErrorCode::NoQueries, Field::Queries, step);
            return Err(v);
        }
        if count > u64::from(limits.max_queries) {
            let v = Violation::new(ErrorCode::TooManyQueries, Field::Queries, count);
            return Err(v);
        }
        Ok(Self {
            queries: Queries::NetworkGrid {
                step,
                width,
                height,
            },
            // At most max_queries, a u32.
            row_count: count as usize,
            ..self
        })
    }

    /// The value rules of the queries: every explicit coordinate finite
    /// ([`ErrorCode::NonFiniteQuery`], detail: the float's index), then every pixel query
    /// on the image, `[0, W] × [0, H]` ([`pixel_query_inside`], the rule the model's
    /// pre-processing applies too; [`ErrorCode::QueryOutsideImage`], detail: the query's
    /// index). Grid queries pass by construction.
    ///
    /// # Errors
    /// The first broken rule.
    pub fn check_queries(&self) -> Result<(), Violation> {
        let Queries::Explicit(q) = self.queries else {
            return Ok(());
        };
        if let Some(i) = first_non_finite(q) {
            return Err(Violation::new(ErrorCode::NonFiniteQuery, Field::Queries, i));
        }
        if let Side::Image(image) = self.source {
            let (w, h) = (image.width as usize, image.height as usize);
            let outside = q
                .chunks_exact(2)
                .position(|xy| !pixel_query_inside(f64::from(xy[0]), f64::from(xy[1]), w, h));
            if let Some(i) = outside {
                return Err(Violation::new(
                    ErrorCode::QueryOutsideImage,
                    Field::Queries,
                    i,
                ));
            }
        }
        Ok(())
    }

    /// Every value rule in the documented order: source points, target points
    /// ([`ErrorCode::NonFinitePoint`], detail: the float's index), then
    /// [`check_queries`](Self::check_queries). One pass over every point: for a handler that
    /// does not read them anyway.
    ///
    /// # Errors
    /// The first broken rule.
    pub fn check_values(&self) -> Result<(), Violation> {
        for (side, field) in [
            (self.source, Field::SourcePoints),
            (self.target, Field::TargetPoints),
        ] {
            if let Side::Cloud(points) = side
                && let Some(i) = first_non_finite(points)
            {
                return Err(Violation::new(ErrorCode::NonFinitePoint, field, i));
            }
        }
        self.check_queries()
    }
}

/// Checks `header` against a payload of `payload.len()` bytes and `limits`, then borrows the
/// sections from `payload`. See `PROTOCOL.md` for the rules and their order.
///
/// Structural only: no byte of the payload is read. The value rules are the handler's
/// ([`ValidRequest::check_values`]).
///
/// # Errors
/// The first rule broken, as a [`Violation`] naming its code, field and offending value.
pub fn validate_request<'a>(
    header: &RequestHeader,
    payload: &'a [u8],
    limits: &Limits,
) -> Result<ValidRequest<'a>, Violation> {
    let h = header;
    let fail = |code, field, detail: u64| Err(Violation::new(code, field, detail));
    if h.magic != MAGIC {
        return fail(ErrorCode::BadMagic, Field::Header, h.magic.into());
    }
    if !(OLDEST_VERSION..=PROTOCOL_VERSION).contains(&h.version) {
        return fail(
            ErrorCode::UnsupportedVersion,
            Field::Header,
            h.version.into(),
        );
    }
    let Some(direction) = Direction::from_u32(h.direction) else {
        return fail(
            ErrorCode::UnknownDirection,
            Field::Header,
            h.direction.into(),
        );
    };
    let Some(mode) = QueryMode::from_u32(h.query_mode) else {
        return fail(
            ErrorCode::UnknownQueryMode,
            Field::Header,
            h.query_mode.into(),
        );
    };
    // Version 1 has no tags: its tag bits are reserved, as they always were.
    let tag_flags = if h.version >= 2 {
        FLAG_SOURCE_TAG | FLAG_TARGET_TAG
    } else {
        0
    };
    if h.flags & !(FLAG_CYCLE | FLAG_COARSE_TO_FINE | tag_flags) != 0 {
        return fail(ErrorCode::ReservedFlags, Field::Header, h.flags.into());
    }
    let options = check_options(h, direction)?;
    let payload_len = payload.len() as u64;
    if payload_len > limits.max_payload_bytes {
        return fail(ErrorCode::PayloadTooLarge, Field::Payload, payload_len);
    }

    let tags = tag_block(h, payload_len)?;

    let source = SideHeader {
        is_image: direction.source_is_image(),
        width: h.source_width,
        height: h.source_height,
        format: h.source_format,
        point_count: h.source_point_count,
        image: h.source_image,
        points: h.source_points,
        image_field: Field::SourceImage,
        points_field: Field::SourcePoints,
    };
    let target = SideHeader {
        is_image: direction.target_is_image(),
        width: h.target_width,
        height: h.target_height,
        format: h.target_format,
        point_count: h.target_point_count,
        image: h.target_image,
        points: h.target_points,
        image_field: Field::TargetImage,
        points_field: Field::TargetPoints,
    };
    source.check(payload_len, limits)?;
    target.check(payload_len, limits)?;

    let dims = direction.source_dims() as u128;
    let row_count = match mode {
        QueryMode::Explicit => {
            if h.grid_step != 0 {
                return fail(ErrorCode::BadGridStep, Field::Queries, h.grid_step.into());
            }
            if h.query_count == 0 {
                return fail(ErrorCode::NoQueries, Field::Queries, 0);
            }
            if h.query_count > limits.max_queries {
                return fail(
                    ErrorCode::TooManyQueries,
                    Field::Queries,
                    h.query_count.into(),
                );
            }
            let expected = u128::from(h.query_count) * dims * 4;
            check_section(h.queries, expected, true, payload_len, Field::Queries)?;
            h.query_count
        }
        QueryMode::Grid => {
            if h.query_count != 0 {
                return fail(
                    ErrorCode::QueriesWithGrid,
                    Field::Queries,
                    h.query_count.into(),
                );
            }
            if h.queries != Section::default() {
                return fail(ErrorCode::UnexpectedField, Field::Queries, h.queries.len);
            }
            if h.grid_step == 0 {
                return fail(ErrorCode::BadGridStep, Field::Queries, 0);
            }
            let step = u64::from(h.grid_step);
            let count = if direction.source_is_image() {
                (u64::from(h.source_width) / step) * (u64::from(h.source_height) / step)
            } else {
                u64::from(h.source_point_count).div_ceil(step)
            };
            if count == 0 {
                return fail(ErrorCode::NoQueries, Field::Queries, step);
            }
            if count > u64::from(limits.max_queries) {
                return fail(ErrorCode::TooManyQueries, Field::Queries, count);
            }
            // At most max_queries, a u32.
            count as u32
        }
    };

    check_overlaps(h, tags)?;

    // Every section is inside the payload and the right length: borrow them.
    let source_side = source.borrow(payload)?;
    let target_side = target.borrow(payload)?;
    let queries = match mode {
        QueryMode::Explicit => Queries::Explicit(floats(payload, h.queries, Field::Queries)?),
        QueryMode::Grid => Queries::Grid { step: h.grid_step },
    };
    let (source_tag, target_tag) = match bytes(payload, tags, Field::Tags)? {
        [] => (None, None),
        block => {
            let mut words = [0u8; TAGS_BYTES];
            words.copy_from_slice(block);
            let (s, t) = FrameTag::read_block(&words);
            let flag = |bit: u32, tag: FrameTag| {
                if h.flags & bit != 0 {
                    return Ok(Some(tag));
                }
                // An untagged side's half of the block is zero, like every unused field.
                match [tag.frame_id, tag.hash].into_iter().find(|&w| w != 0) {
                    Some(value) => Err(Violation::new(
                        ErrorCode::UnexpectedField,
                        Field::Tags,
                        value,
                    )),
                    None => Ok(None),
                }
            };
            (flag(FLAG_SOURCE_TAG, s)?, flag(FLAG_TARGET_TAG, t)?)
        }
    };
    Ok(ValidRequest {
        request_id: h.request_id,
        version: h.version,
        source_tag,
        target_tag,
        direction,
        source: source_side,
        target: target_side,
        queries,
        row_count: row_count as usize,
        deadline_ms: h.deadline_ms,
        options,
    })
}

/// The header fields of one side, so that source and target share one set of rules.
struct SideHeader {
    is_image: bool,
    width: u32,
    height: u32,
    format: u32,
    point_count: u32,
    image: Section,
    points: Section,
    image_field: Field,
    points_field: Field,
}

impl SideHeader {
    /// Every rule on this side's sizes, counts and sections, without reading the payload.
    fn check(&self, payload_len: u64, limits: &Limits) -> Result<(), Violation> {
        let fail = |code, field, detail: u64| Err(Violation::new(code, field, detail));
        let (img, pts) = (self.image_field, self.points_field);
        if self.is_image {
            if PixelFormat::from_u32(self.format) != Some(PixelFormat::Rgb8) {
                return fail(ErrorCode::UnsupportedPixelFormat, img, self.format.into());
            }
            if self.width == 0 || self.height == 0 {
                let other = self.width.max(self.height);
                return fail(ErrorCode::ZeroImageSize, img, other.into());
            }
            let side = self.width.max(self.height);
            if side > limits.max_image_side {
                return fail(ErrorCode::ImageTooLarge, img, side.into());
            }
            if self.point_count != 0 {
                return fail(ErrorCode::UnexpectedField, pts, self.point_count.into());
            }
            if self.points != Section::default() {
                return fail(ErrorCode::UnexpectedField, pts, self.points.len);
            }
            let expected = u128::from(self.width) * u128::from(self.height) * 3;
            check_section(self.image, expected, false, payload_len, img)
        } else {
            if self.format != PixelFormat::None as u32 {
                return fail(ErrorCode::UnsupportedPixelFormat, img, self.format.into());
            }
            if self.width != 0 || self.height != 0 {
                let value = self.width.max(self.height);
                return fail(ErrorCode::UnexpectedField, img, value.into());
            }
            if self.image != Section::default() {
                return fail(ErrorCode::UnexpectedField, img, self.image.len);
            }
            if self.point_count == 0 {
                return fail(ErrorCode::NoPoints, pts, 0);
            }
            if self.point_count > limits.max_points {
                return fail(ErrorCode::TooManyPoints, pts, self.point_count.into());
            }
            let expected = u128::from(self.point_count) * 12;
            check_section(self.points, expected, true, payload_len, pts)
        }
    }

    /// The side's slice of the payload; call only after [`check`](Self::check) passed.
    fn borrow<'a>(&self, payload: &'a [u8]) -> Result<Side<'a>, Violation> {
        if self.is_image {
            let rgb = bytes(payload, self.image, self.image_field)?;
            Ok(Side::Image(ImageView {
                width: self.width,
                height: self.height,
                rgb,
            }))
        } else {
            let points = floats(payload, self.points, self.points_field)?;
            Ok(Side::Cloud(points))
        }
    }
}

/// Bounds, then alignment (for `f32` sections), then exact length.
fn check_section(
    section: Section,
    expected_len: u128,
    is_f32: bool,
    payload_len: u64,
    field: Field,
) -> Result<(), Violation> {
    let end = u128::from(section.offset) + u128::from(section.len);
    if end > u128::from(payload_len) {
        return Err(Violation::new(
            ErrorCode::SectionOutOfBounds,
            field,
            section.offset,
        ));
    }
    if is_f32 && !section.offset.is_multiple_of(4) {
        return Err(Violation::new(
            ErrorCode::SectionMisaligned,
            field,
            section.offset,
        ));
    }
    if u128::from(section.len) != expected_len {
        return Err(Violation::new(
            ErrorCode::SectionLengthMismatch,
            field,
            section.len,
        ));
    }
    Ok(())
}

/// No two non-empty sections may share a byte.
/// The tag block of a tagged request: the first [`TAGS_BYTES`] of the payload (an absent
/// section when no tag flag is set).
fn tag_block(h: &RequestHeader, payload_len: u64) -> Result<Section, Violation> {
    if h.flags & (FLAG_SOURCE_TAG | FLAG_TARGET_TAG) == 0 {
        return Ok(Section::default());
    }
    let block = Section {
        offset: 0,
        len: TAGS_BYTES as u64,
    };
    if payload_len < block.len {
        return Err(Violation::new(
            ErrorCode::SectionOutOfBounds,
            Field::Tags,
            0,
        ));
    }
    Ok(block)
}

fn check_overlaps(h: &RequestHeader, tags: Section) -> Result<(), Violation> {
    let mut sections = [
        (tags, Field::Tags),
        (h.source_image, Field::SourceImage),
        (h.target_image, Field::TargetImage),
        (h.source_points, Field::SourcePoints),
        (h.target_points, Field::TargetPoints),
        (h.queries, Field::Queries),
    ];
    // At equal offsets the section later in the header is the one reported: the fields'
    // wire values follow the header order, so they break the ties. (`core` has no stable
    // sort, and this crate needs no `alloc`.)
    // The tag block, at offset 0, goes first: a section starting inside it is the one
    // reported.
    let rank = |field: Field| {
        if field == Field::Tags {
            0
        } else {
            field as u32
        }
    };
    sections.sort_unstable_by_key(|&(s, field)| (s.offset, rank(field)));
    let mut end = 0u64;
    for (section, field) in sections.iter().filter(|(s, _)| s.len != 0) {
        if section.offset < end {
            return Err(Violation::new(
                ErrorCode::SectionsOverlap,
                *field,
                section.offset,
            ));
        }
        // In bounds (checked before), so no overflow.
        end = section.offset + section.len;
    }
    Ok(())
}

/// The bytes of a section that [`check_section`] accepted.
fn bytes(payload: &[u8], section: Section, field: Field) -> Result<&[u8], Violation> {
    let out_of_bounds = || Violation::new(ErrorCode::SectionOutOfBounds, field, section.offset);
    let start = usize::try_from(section.offset).map_err(|_| out_of_bounds())?;
    let len = usize::try_from(section.len).map_err(|_| out_of_bounds())?;
    payload
        .get(start..start.checked_add(len).ok_or_else(out_of_bounds)?)
        .ok_or_else(out_of_bounds)
}

/// The floats of a section; a payload that itself starts misaligned is reported as a
/// misaligned section.
fn floats(payload: &[u8], section: Section, field: Field) -> Result<&[f32], Violation> {
    bytemuck::try_cast_slice(bytes(payload, section, field)?)
        .map_err(|_| Violation::new(ErrorCode::SectionMisaligned, field, section.offset))
}

/// Index of the first NaN or infinity: the value rule of points and queries
/// ([`ErrorCode::NonFinitePoint`], [`ErrorCode::NonFiniteQuery`], detail: this index). Scans
/// in blocks without early exit inside a block, so the common all-finite case vectorises.
pub fn first_non_finite(values: &[f32]) -> Option<usize> {
    const BLOCK: usize = 256;
    values
        .chunks(BLOCK)
        .enumerate()
        .find(|(_, block)| {
            block.iter().fold(false, |bad, v| {
                bad | (v.to_bits() & 0x7f80_0000 == 0x7f80_0000)
            })
        })
        .and_then(|(b, block)| {
            let i = block.iter().position(|v| !v.is_finite())?;
            Some(b * BLOCK + i)
        })
}
