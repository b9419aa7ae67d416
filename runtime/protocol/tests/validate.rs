//! Validation properties: hostile headers never panic, well-formed requests pass and borrow
//! exactly what the client wrote, every broken rule maps to its own code, and the structural
//! stage leaves the value rules to the handler.

use proptest::prelude::*;
use unicorrn_protocol::{
    Direction, ErrorCode, FLAG_SOURCE_TAG, FLAG_TARGET_TAG, Field, FrameTag, Limits, Queries,
    QueryShape, RequestHeader, Section, Side, SideShape, TAGS_BYTES, layout_request,
    layout_tagged_request, validate_request,
};

/// A payload buffer that is 8-byte aligned, as iceoryx2's (64-aligned) payloads are.
struct Payload {
    words: Vec<u64>,
    len: usize,
}

impl Payload {
    fn zeroed(len: usize) -> Self {
        Self {
            words: vec![0; len.div_ceil(8)],
            len,
        }
    }
    fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }
    fn bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut(&mut self.words)[..self.len]
    }
    fn floats_mut(&mut self, s: Section) -> &mut [f32] {
        let (start, len) = (s.offset as usize, s.len as usize);
        bytemuck::cast_slice_mut(&mut self.bytes_mut()[start..start + len])
    }
}

/// A small well-formed request: `(header, payload)`, with deterministic contents from `seed`.
fn well_formed(
    source: SideShape,
    target: SideShape,
    queries: QueryShape,
    seed: u32,
) -> (RequestHeader, Payload) {
    let layout = layout_request(7, source, target, queries).expect("small shapes fit");
    let h = layout.header;
    let mut payload = Payload::zeroed(layout.payload_len);
    let value = |i: usize| ((i as u32).wrapping_mul(2_654_435_761) ^ seed) % 1000;
    for s in [h.source_image, h.target_image] {
        let (start, len) = (s.offset as usize, s.len as usize);
        for (i, b) in payload.bytes_mut()[start..start + len]
            .iter_mut()
            .enumerate()
        {
            *b = value(i) as u8;
        }
    }
    for s in [h.source_points, h.target_points] {
        for (i, f) in payload.floats_mut(s).iter_mut().enumerate() {
            *f = value(i) as f32 / 100.0 - 5.0;
        }
    }
    let (w, hgt) = (h.source_width.max(1), h.source_height.max(1));
    for (i, f) in payload.floats_mut(h.queries).iter_mut().enumerate() {
        *f = if h.source_width > 0 {
            // Pixel queries on the image, edges included: [0, W] × [0, H].
            (value(i) % if i % 2 == 0 { w + 1 } else { hgt + 1 }) as f32
        } else {
            value(i) as f32 / 100.0
        };
    }
    (h, payload)
}

fn side() -> impl Strategy<Value = SideShape> {
    prop_oneof![
        (1u32..40, 1u32..30).prop_map(|(width, height)| SideShape::Image { width, height }),
        (1u32..200).prop_map(|points| SideShape::Cloud { points }),
    ]
}

fn query_shape() -> impl Strategy<Value = QueryShape> {
    prop_oneof![
        (1u32..50).prop_map(|count| QueryShape::Explicit { count }),
        (1u32..4).prop_map(|step| QueryShape::Grid { step }),
    ]
}

/// Mostly plausible values with the extremes mixed in.
fn hostile_u32() -> impl Strategy<Value = u32> {
    prop_oneof![
        0u32..8,
        0u32..5000,
        Just(u32::MAX),
        Just(u32::MAX / 3),
        any::<u32>()
    ]
}

fn hostile_u64() -> impl Strategy<Value = u64> {
    prop_oneof![
        0u64..64,
        0u64..20_000,
        Just(u64::MAX),
        Just(u64::MAX - 3),
        any::<u64>()
    ]
}

fn hostile_section() -> impl Strategy<Value = Section> {
    (hostile_u64(), hostile_u64()).prop_map(|(offset, len)| Section { offset, len })
}

fn hostile_header() -> impl Strategy<Value = RequestHeader> {
    (
        (
            prop_oneof![Just(unicorrn_protocol::MAGIC), any::<u32>()],
            0u32..3,
            any::<u64>(),
        ),
        (hostile_u32(), hostile_u32(), hostile_u32(), hostile_u32()),
        proptest::collection::vec(hostile_u32(), 10),
        proptest::collection::vec(hostile_section(), 5),
    )
        .prop_map(
            |((magic, version, request_id), (d, m, f, g), v, s)| RequestHeader {
                magic,
                version,
                request_id,
                direction: d % 5,
                query_mode: m % 3,
                flags: f % 5,
                grid_step: g,
                source_width: v[0],
                source_height: v[1],
                source_format: v[2] % 3,
                target_width: v[3],
                target_height: v[4],
                target_format: v[5] % 3,
                source_point_count: v[6],
                target_point_count: v[7],
                query_count: v[8],
                deadline_ms: v[9],
                cycle_radius: f32::from_bits(v[9].rotate_left(7)),
                voxel_size: if v[8] % 2 == 0 {
                    0.0
                } else {
                    f32::from_bits(v[8])
                },
                seed: request_id,
                client_listener_lo: 0,
                client_listener_hi: 0,
                source_image: s[0],
                target_image: s[1],
                source_points: s[2],
                target_points: s[3],
                queries: s[4],
            },
        )
}

proptest! {
    #[test]
    fn hostile_headers_never_panic(header in hostile_header(), len in 0usize..20_000) {
        let payload = Payload::zeroed(len);
        if let Ok(valid) = validate_request(&header, payload.bytes(), &Limits::default()) {
            // Whatever passed is inside the payload and consistent with its header.
            prop_assert!(valid.row_count >= 1);
            prop_assert!(!valid.source.is_empty() && !valid.target.is_empty());
            let mut q = [0f32; 3];
            prop_assert!(valid.query(valid.row_count - 1, &mut q).is_some());
            prop_assert!(valid.query(valid.row_count, &mut q).is_none());
            // The value rules read what passed: no panic either.
            let _ = valid.check_values();
        }
    }

    #[test]
    fn one_hostile_field_in_a_good_request_never_panics(
        source in side(), target in side(), queries in query_shape(),
        which in 0usize..24, value in hostile_u64(),
    ) {
        let (mut h, payload) = well_formed(source, target, queries, 1);
        let v32 = value as u32;
        let sections = [h.source_image, h.target_image, h.source_points, h.target_points, h.queries];
        let mut section = sections[which % 5];
        if which % 2 == 0 { section.offset = value } else { section.len = value }
        match which {
            0 => h.direction = v32, 1 => h.query_mode = v32, 2 => h.grid_step = v32,
            3 => h.source_width = v32, 4 => h.source_height = v32, 5 => h.target_width = v32,
            6 => h.target_height = v32, 7 => h.source_point_count = v32,
            8 => h.target_point_count = v32, 9 => h.query_count = v32,
            10 | 11 => h.source_image = section, 12 | 13 => h.target_image = section,
            14 | 15 => h.source_points = section, 16 | 17 => h.target_points = section,
            _ => h.queries = section,
        }
        let _ = validate_request(&h, payload.bytes(), &Limits::default());
    }

    #[test]
    fn well_formed_requests_pass_and_borrow_what_was_written(
        source in side(), target in side(), queries in query_shape(), seed in any::<u32>(),
    ) {
        let (h, payload) = well_formed(source, target, queries, seed);
        let valid = validate_request(&h, payload.bytes(), &Limits::default());
        // A grid coarser than the image yields no queries: the one legitimate refusal.
        if let Err(v) = valid {
            prop_assert_eq!(v.code, ErrorCode::NoQueries);
            prop_assert!(matches!(queries, QueryShape::Grid { .. }), "only a grid may yield no queries");
            return Ok(());
        }
        let valid = valid.expect("checked above");
        let bytes = payload.bytes();
        let section = |s: Section| &bytes[s.offset as usize..(s.offset + s.len) as usize];
        for (side, image, points) in [
            (valid.source, h.source_image, h.source_points),
            (valid.target, h.target_image, h.target_points),
        ] {
            match side {
                Side::Image(view) => prop_assert_eq!(view.rgb, section(image)),
                Side::Cloud(p) => prop_assert_eq!(bytemuck::cast_slice::<f32, u8>(p), section(points)),
            }
        }
        match (valid.queries, queries) {
            (Queries::Explicit(q), QueryShape::Explicit { count }) => {
                prop_assert_eq!(bytemuck::cast_slice::<f32, u8>(q), section(h.queries));
                prop_assert_eq!(valid.row_count, count as usize);
            }
            (Queries::Grid { step }, QueryShape::Grid { step: asked }) => prop_assert_eq!(step, asked),
            (got, asked) => prop_assert!(false, "queries {:?} for {:?}", got, asked),
        }
        let direction = Direction::from_u32(h.direction).expect("layout writes a valid one");
        prop_assert_eq!(valid.direction, direction);
        prop_assert_eq!(valid.response_floats(), valid.row_count * direction.row_floats());
    }

    #[test]
    fn every_broken_rule_maps_to_its_code(
        source in side(), target in side(), count in 1u32..50, rule in 0usize..RULES.len(),
    ) {
        let (mut h, mut payload) = well_formed(source, target, QueryShape::Explicit { count }, 3);
        let mut limits = Limits::default();
        let (broken, expected) = RULES[rule](&mut h, &mut payload, &mut limits);
        if !broken {
            // This rule does not apply to these shapes (e.g. an image rule on two clouds).
            return Ok(());
        }
        // Structural validation, then the value rules a handler applies.
        let got = validate_request(&h, payload.bytes(), &limits).and_then(|v| v.check_values());
        let got = got.err().map(|v| (v.code, v.field));
        prop_assert_eq!(got, Some(expected), "rule {}", rule);
    }
}

type Rule = fn(&mut RequestHeader, &mut Payload, &mut Limits) -> (bool, (ErrorCode, Field));

/// Each entry breaks one rule of a well-formed explicit-query request (when the rule applies
/// to its shapes) and names the code and field the server must answer with.
const RULES: [Rule; 27] = [
    |h, _, _| {
        h.magic ^= 1;
        (true, (ErrorCode::BadMagic, Field::Header))
    },
    |h, _, _| {
        h.version = 3;
        (true, (ErrorCode::UnsupportedVersion, Field::Header))
    },
    |h, _, _| {
        h.direction = 4;
        (true, (ErrorCode::UnknownDirection, Field::Header))
    },
    |h, _, _| {
        h.query_mode = 2;
        (true, (ErrorCode::UnknownQueryMode, Field::Header))
    },
    |h, _, _| {
        h.flags = 16;
        (true, (ErrorCode::ReservedFlags, Field::Header))
    },
    // Version 1 has no tags: the tag bits are reserved there.
    |h, _, _| {
        h.version = 1;
        h.flags = FLAG_TARGET_TAG;
        (true, (ErrorCode::ReservedFlags, Field::Header))
    },
    // Coarse-to-fine is an img2img mode; cycle and coarse-to-fine exclude each other.
    |h, _, _| {
        h.flags = if h.direction == 0 { 3 } else { 2 };
        (true, (ErrorCode::BadOption, Field::Header))
    },
    |h, _, _| {
        h.voxel_size = -0.5;
        (true, (ErrorCode::BadOption, Field::Header))
    },
    |_, p, l| {
        l.max_payload_bytes = p.len as u64 - 1;
        (true, (ErrorCode::PayloadTooLarge, Field::Payload))
    },
    |h, _, _| {
        h.source_format = if h.source_width > 0 { 0 } else { 1 };
        (
            true,
            (ErrorCode::UnsupportedPixelFormat, Field::SourceImage),
        )
    },
    |h, _, _| {
        let img = h.source_width > 0;
        h.source_height = 0;
        (img, (ErrorCode::ZeroImageSize, Field::SourceImage))
    },
    |h, _, l| {
        l.max_image_side = h.target_width.max(h.target_height).saturating_sub(1);
        let img = h.target_width > 0 && h.source_width == 0;
        (img, (ErrorCode::ImageTooLarge, Field::TargetImage))
    },
    |h, _, _| {
        let img = h.source_width > 0;
        h.source_point_count = 3;
        (img, (ErrorCode::UnexpectedField, Field::SourcePoints))
    },
    |h, _, _| {
        let pcd = h.target_width == 0;
        h.target_height = 5;
        (pcd, (ErrorCode::UnexpectedField, Field::TargetImage))
    },
    |h, _, _| {
        let pcd = h.source_width == 0;
        h.source_point_count = 0;
        (pcd, (ErrorCode::NoPoints, Field::SourcePoints))
    },
    |h, _, l| {
        l.max_points = h.target_point_count.saturating_sub(1);
        let pcd = h.target_width == 0 && h.source_width > 0;
        (pcd, (ErrorCode::TooManyPoints, Field::TargetPoints))
    },
    // A count past the end of the payload.
    |h, p, _| {
        h.query_count += (p.len as u32) / 8 + 1;
        h.queries.len = h.query_count as u64 * if h.source_width > 0 { 8 } else { 12 };
        (true, (ErrorCode::SectionOutOfBounds, Field::Queries))
    },
    // An offset whose end overflows.
    |h, _, _| {
        let f = if h.source_width > 0 {
            h.source_image.offset = u64::MAX - 2;
            Field::SourceImage
        } else {
            h.source_points.offset = u64::MAX - 2;
            Field::SourcePoints
        };
        (true, (ErrorCode::SectionOutOfBounds, f))
    },
    |h, _, _| {
        let pcd = h.target_width == 0 && h.target_points.len >= 24;
        if pcd {
            h.target_points.offset += 2;
            h.target_points.len -= 12;
        }
        (pcd, (ErrorCode::SectionMisaligned, Field::TargetPoints))
    },
    |h, _, _| {
        h.queries.len -= 4;
        (true, (ErrorCode::SectionLengthMismatch, Field::Queries))
    },
    |h, _, _| {
        h.grid_step = 2;
        (true, (ErrorCode::BadGridStep, Field::Queries))
    },
    |h, _, _| {
        h.query_count = 0;
        (true, (ErrorCode::NoQueries, Field::Queries))
    },
    |h, _, l| {
        l.max_queries = h.query_count - 1;
        (true, (ErrorCode::TooManyQueries, Field::Queries))
    },
    |h, _, _| {
        // The queries moved onto the first section (same start, shorter than the payload).
        h.queries.offset = 0;
        (true, (ErrorCode::SectionsOverlap, Field::Queries))
    },
    |h, p, _| {
        let pcd = h.target_width == 0;
        if pcd {
            let s = h.target_points;
            p.floats_mut(s)[s.len as usize / 4 - 1] = f32::NAN;
        }
        (pcd, (ErrorCode::NonFinitePoint, Field::TargetPoints))
    },
    |h, p, _| {
        let s = h.queries;
        p.floats_mut(s)[0] = f32::INFINITY;
        (true, (ErrorCode::NonFiniteQuery, Field::Queries))
    },
    |h, p, _| {
        let img = h.source_width > 0;
        let s = h.queries;
        p.floats_mut(s)[1] = h.source_height as f32 + 0.5;
        (img, (ErrorCode::QueryOutsideImage, Field::Queries))
    },
];

#[test]
fn grid_queries_follow_the_documented_order() {
    let (h, payload) = well_formed(
        SideShape::Image {
            width: 10,
            height: 7,
        },
        SideShape::Cloud { points: 5 },
        QueryShape::Grid { step: 3 },
        0,
    );
    let valid = validate_request(&h, payload.bytes(), &Limits::default()).expect("well formed");
    // (10 / 3) · (7 / 3) = 3 · 2 queries, row-major from the top-left corner.
    assert_eq!(valid.row_count, 6);
    let mut q = [0f32; 2];
    let all: Vec<[f32; 2]> = (0..6)
        .map(|i| {
            valid.query(i, &mut q).expect("in range");
            q
        })
        .collect();
    assert_eq!(
        all,
        [[0., 0.], [3., 0.], [6., 0.], [0., 3.], [3., 3.], [6., 3.]]
    );
}

#[test]
fn the_offending_value_is_reported() {
    let (mut h, mut payload) = well_formed(
        SideShape::Cloud { points: 100 },
        SideShape::Cloud { points: 50 },
        QueryShape::Explicit { count: 4 },
        0,
    );
    let s = h.source_points;
    payload.floats_mut(s)[37] = f32::NAN;
    let v = validate_request(&h, payload.bytes(), &Limits::default())
        .expect("structurally sound")
        .check_values()
        .expect_err("a NaN point");
    assert_eq!(
        (v.code, v.field, v.detail),
        (ErrorCode::NonFinitePoint, Field::SourcePoints, 37)
    );
    payload.floats_mut(s)[37] = 0.0;
    h.version = 9;
    let v = validate_request(&h, payload.bytes(), &Limits::default()).expect_err("version 9");
    assert_eq!((v.code, v.detail), (ErrorCode::UnsupportedVersion, 9));
}

#[test]
fn structural_validation_leaves_the_values_to_the_handler() {
    let (h, mut payload) = well_formed(
        SideShape::Image {
            width: 20,
            height: 10,
        },
        SideShape::Cloud { points: 30 },
        QueryShape::Explicit { count: 4 },
        0,
    );
    let limits = Limits::default();
    payload.floats_mut(h.target_points)[7] = f32::INFINITY;
    payload.floats_mut(h.queries)[3] = 10.5;
    // A NaN point and a query below the image pass the structural stage…
    let valid = validate_request(&h, payload.bytes(), &limits).expect("structurally sound");
    // …and the value rules name them, points first.
    let v = valid.check_values().expect_err("an infinite point");
    assert_eq!(
        (v.code, v.field, v.detail),
        (ErrorCode::NonFinitePoint, Field::TargetPoints, 7)
    );
    let v = valid
        .check_queries()
        .expect_err("query 1 has y = 10.5 > 10");
    assert_eq!(
        (v.code, v.field, v.detail),
        (ErrorCode::QueryOutsideImage, Field::Queries, 1)
    );
    payload.floats_mut(h.queries)[2] = f32::NAN;
    let valid = validate_request(&h, payload.bytes(), &limits).expect("structurally sound");
    let v = valid.check_queries().expect_err("a NaN query");
    assert_eq!((v.code, v.detail), (ErrorCode::NonFiniteQuery, 2));
}

#[test]
fn a_cycle_grid_is_laid_on_the_network_image() {
    let (mut h, payload) = well_formed(
        SideShape::Image {
            width: 30,
            height: 20,
        },
        SideShape::Image {
            width: 30,
            height: 20,
        },
        QueryShape::Grid { step: 4 },
        0,
    );
    let limits = Limits::default();
    let plain = validate_request(&h, payload.bytes(), &limits).expect("well formed");
    // Without the cycle flag the grid stays on the source image: (30 / 4) · (20 / 4).
    let unchanged = plain.on_network_grid((16, 12), &limits).expect("no change");
    assert_eq!(
        (unchanged.row_count, unchanged.queries),
        (35, plain.queries)
    );
    h.flags = unicorrn_protocol::FLAG_CYCLE;
    let cycle = validate_request(&h, payload.bytes(), &limits).expect("well formed");
    let net = cycle
        .on_network_grid((16, 12), &limits)
        .expect("16 × 12 has a 4-px grid");
    // (16 / 4) · (12 / 4) network points, scaled by 30/16 and 20/12 and truncated.
    assert_eq!(net.row_count, 12);
    let mut q = [0f32; 2];
    let all: Vec<[f32; 2]> = (0..12)
        .map(|i| {
            net.query(i, &mut q).expect("in range");
            q
        })
        .collect();
    let expected: Vec<[f32; 2]> = (0..3)
        .flat_map(|row| {
            (0..4).map(move |col| {
                let x = (col * 4) as f32 * (30.0f64 / 16.0) as f32;
                let y = (row * 4) as f32 * (20.0f64 / 12.0) as f32;
                [x.trunc(), y.trunc()]
            })
        })
        .collect();
    assert_eq!(all, expected);
    assert!(net.query(12, &mut q).is_none());
    let v = cycle
        .on_network_grid((3, 12), &limits)
        .expect_err("3 px wide, step 4");
    assert_eq!((v.code, v.detail), (ErrorCode::NoQueries, 4));
    let mut tight = limits;
    tight.max_queries = 11;
    let v = cycle
        .on_network_grid((16, 12), &tight)
        .expect_err("12 > 11");
    assert_eq!((v.code, v.detail), (ErrorCode::TooManyQueries, 12));
}

/// Reads little-endian fields off a byte slice, front to back.
struct Fields<'a>(&'a [u8]);

impl Fields<'_> {
    fn u32(&mut self) -> u32 {
        let (head, rest) = self.0.split_at(4);
        self.0 = rest;
        u32::from_le_bytes(head.try_into().expect("4 bytes"))
    }
    fn u64(&mut self) -> u64 {
        let (head, rest) = self.0.split_at(8);
        self.0 = rest;
        u64::from_le_bytes(head.try_into().expect("8 bytes"))
    }
    fn section(&mut self) -> Section {
        Section {
            offset: self.u64(),
            len: self.u64(),
        }
    }
}

/// The header a server would see if a client wrote these 184 bytes into shared memory: the
/// fields in `PROTOCOL.md` order, little-endian.
fn header_from_bytes(b: &[u8; 184]) -> RequestHeader {
    let mut f = Fields(b);
    RequestHeader {
        magic: f.u32(),
        version: f.u32(),
        request_id: f.u64(),
        direction: f.u32(),
        query_mode: f.u32(),
        flags: f.u32(),
        grid_step: f.u32(),
        source_width: f.u32(),
        source_height: f.u32(),
        source_format: f.u32(),
        target_width: f.u32(),
        target_height: f.u32(),
        target_format: f.u32(),
        source_point_count: f.u32(),
        target_point_count: f.u32(),
        query_count: f.u32(),
        deadline_ms: f.u32(),
        cycle_radius: f32::from_bits(f.u32()),
        voxel_size: f32::from_bits(f.u32()),
        seed: f.u64(),
        client_listener_lo: f.u64(),
        client_listener_hi: f.u64(),
        source_image: f.section(),
        target_image: f.section(),
        source_points: f.section(),
        target_points: f.section(),
        queries: f.section(),
    }
}

/// Everything a handler may call on a request that passed: none of it may panic.
fn exercise(valid: &unicorrn_protocol::ValidRequest<'_>) {
    let mut q = [0f32; 3];
    for i in [0, 1, valid.row_count / 2, valid.row_count.saturating_sub(1)] {
        let _ = valid.query(i, &mut q);
    }
    let _ = valid.query(valid.row_count, &mut q);
    let _ = valid.check_queries();
    let _ = valid.check_values();
    let _ = valid.response_floats();
}

proptest! {
    /// Arbitrary header bytes and arbitrary payload bytes, the payload sometimes one byte
    /// off its alignment: `validate_request` and the value rules answer, never panic.
    #[test]
    fn arbitrary_bytes_never_panic(
        head in proptest::collection::vec(any::<u8>(), 184),
        valid_magic in any::<bool>(),
        body in proptest::collection::vec(any::<u8>(), 0..4096),
        misalign in any::<bool>(),
    ) {
        let mut bytes = [0u8; 184];
        bytes.copy_from_slice(&head);
        if valid_magic {
            // Past the first two checks, so that the rest of the header is looked at.
            bytes[..4].copy_from_slice(&unicorrn_protocol::MAGIC.to_le_bytes());
            bytes[4..8].copy_from_slice(&unicorrn_protocol::PROTOCOL_VERSION.to_le_bytes());
        }
        let header = header_from_bytes(&bytes);
        let mut payload = Payload::zeroed(body.len() + 1);
        payload.bytes_mut()[usize::from(misalign)..][..body.len()].copy_from_slice(&body);
        let slice = &payload.bytes()[usize::from(misalign)..][..body.len()];
        if let Ok(valid) = validate_request(&header, slice, &Limits::default()) {
            exercise(&valid);
        }
    }

    /// A well-formed request with random bytes of its header overwritten, and random
    /// payload contents (NaN and infinite floats among them).
    #[test]
    fn corrupted_good_requests_never_panic(
        source in side(), target in side(), queries in query_shape(),
        flips in proptest::collection::vec((0usize..184, any::<u8>()), 1..6),
        noise in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..64),
    ) {
        let (h, mut payload) = well_formed(source, target, queries, 5);
        let mut bytes = header_bytes(&h);
        for (at, v) in flips {
            bytes[at] = v;
        }
        let header = header_from_bytes(&bytes);
        let len = payload.bytes().len();
        if len > 0 {
            for (at, v) in noise {
                payload.bytes_mut()[at % len] = v;
            }
        }
        if let Ok(valid) = validate_request(&header, payload.bytes(), &Limits::default()) {
            exercise(&valid);
        }
    }
}

/// The inverse of [`header_from_bytes`].
fn header_bytes(h: &RequestHeader) -> [u8; 184] {
    let mut out = Vec::with_capacity(184);
    out.extend(h.magic.to_le_bytes());
    out.extend(h.version.to_le_bytes());
    out.extend(h.request_id.to_le_bytes());
    for v in [
        h.direction,
        h.query_mode,
        h.flags,
        h.grid_step,
        h.source_width,
        h.source_height,
        h.source_format,
        h.target_width,
        h.target_height,
        h.target_format,
        h.source_point_count,
        h.target_point_count,
        h.query_count,
        h.deadline_ms,
        h.cycle_radius.to_bits(),
        h.voxel_size.to_bits(),
    ] {
        out.extend(v.to_le_bytes());
    }
    for v in [h.seed, h.client_listener_lo, h.client_listener_hi] {
        out.extend(v.to_le_bytes());
    }
    for s in [
        h.source_image,
        h.target_image,
        h.source_points,
        h.target_points,
        h.queries,
    ] {
        out.extend(s.offset.to_le_bytes());
        out.extend(s.len.to_le_bytes());
    }
    out.try_into().expect("184 bytes")
}

#[test]
fn header_bytes_round_trip() {
    let (h, _) = well_formed(
        SideShape::Image {
            width: 20,
            height: 10,
        },
        SideShape::Cloud { points: 30 },
        QueryShape::Explicit { count: 4 },
        0,
    );
    assert_eq!(header_from_bytes(&header_bytes(&h)), h);
}

/// One rule for pixel queries (`unicorrn_protocol::rules`): `[0, W] × [0, H]` on the wire
/// too, at the boundary values.
#[test]
fn pixel_queries_at_the_image_boundary() {
    let (h, mut payload) = well_formed(
        SideShape::Image {
            width: 20,
            height: 10,
        },
        SideShape::Image {
            width: 20,
            height: 10,
        },
        QueryShape::Explicit { count: 1 },
        0,
    );
    let below_w = f32::from_bits(20f32.to_bits() - 1);
    let above_w = f32::from_bits(20f32.to_bits() + 1);
    let above_h = f32::from_bits(10f32.to_bits() + 1);
    let cases: [([f32; 2], Option<ErrorCode>); 9] = [
        ([0.0, 0.0], None),
        ([-0.0, -0.0], None),
        ([below_w, 9.5], None),
        ([20.0, 10.0], None),
        ([above_w, 0.0], Some(ErrorCode::QueryOutsideImage)),
        ([0.0, above_h], Some(ErrorCode::QueryOutsideImage)),
        ([-1e-30, 0.0], Some(ErrorCode::QueryOutsideImage)),
        ([f32::NAN, 0.0], Some(ErrorCode::NonFiniteQuery)),
        ([0.0, f32::INFINITY], Some(ErrorCode::NonFiniteQuery)),
    ];
    for (xy, expected) in cases {
        payload.floats_mut(h.queries).copy_from_slice(&xy);
        let valid = validate_request(&h, payload.bytes(), &Limits::default()).expect("sound");
        let got = valid.check_queries().err().map(|v| v.code);
        assert_eq!(got, expected, "query {xy:?} of a 20×10 image");
        // The same answer as the shared rule.
        let inside =
            unicorrn_protocol::pixel_query_inside(f64::from(xy[0]), f64::from(xy[1]), 20, 10);
        assert_eq!(inside, expected.is_none(), "{xy:?}");
    }
}

/// A tagged request: its layout, with the tag block written.
fn tagged(source: Option<FrameTag>, target: Option<FrameTag>) -> (RequestHeader, Payload) {
    let layout = layout_tagged_request(
        9,
        SideShape::Image {
            width: 8,
            height: 6,
        },
        SideShape::Cloud { points: 5 },
        QueryShape::Grid { step: 2 },
        [source.is_some(), target.is_some()],
    )
    .expect("small shapes fit");
    let mut payload = Payload::zeroed(layout.payload_len);
    payload.bytes_mut()[..TAGS_BYTES].copy_from_slice(&FrameTag::write_block(source, target));
    (layout.header, payload)
}

#[test]
fn tags_travel_in_the_block_before_the_sections() {
    let (a, b) = (
        FrameTag {
            frame_id: 41,
            hash: 0xdead_beef,
        },
        FrameTag {
            frame_id: u64::MAX,
            hash: 7,
        },
    );
    for (source, target) in [(Some(a), Some(b)), (Some(a), None), (None, Some(b))] {
        let (h, payload) = tagged(source, target);
        assert!(h.source_image.offset >= TAGS_BYTES as u64, "{h:?}");
        let valid = validate_request(&h, payload.bytes(), &Limits::default()).expect("valid");
        assert_eq!((valid.source_tag, valid.target_tag), (source, target));
        assert_eq!(valid.version, 2);
    }
    // No tag flag: no block, and the sections start at 0 as in version 1.
    let (h, payload) = tagged(None, None);
    assert_eq!(h.source_image.offset, 0);
    let valid = validate_request(&h, payload.bytes(), &Limits::default()).expect("valid");
    assert_eq!((valid.source_tag, valid.target_tag), (None, None));
    // The same request in version 1: answered as it always was.
    let v1 = RequestHeader { version: 1, ..h };
    let valid = validate_request(&v1, payload.bytes(), &Limits::default()).expect("valid v1");
    assert_eq!(valid.version, 1);
}

#[test]
fn a_malformed_tag_block_is_refused_by_name() {
    let tag = FrameTag {
        frame_id: 1,
        hash: 2,
    };
    let refused = |h: &RequestHeader, payload: &[u8]| {
        let v = validate_request(h, payload, &Limits::default()).expect_err("refused");
        (v.code, v.field, v.detail)
    };
    // An untagged side's half must be zero.
    let (h, mut payload) = tagged(Some(tag), None);
    payload.bytes_mut()[16] = 5;
    assert_eq!(
        refused(&h, payload.bytes()),
        (ErrorCode::UnexpectedField, Field::Tags, 5)
    );
    // A payload too short for the block.
    let (mut h, _) = tagged(Some(tag), None);
    h.source_image = Section::default();
    let short = Payload::zeroed(TAGS_BYTES - 1);
    assert_eq!(
        refused(&h, short.bytes()),
        (ErrorCode::SectionOutOfBounds, Field::Tags, 0)
    );
    // A section inside the block: the section is named.
    let (h, payload) = tagged(None, None);
    let h = RequestHeader {
        flags: FLAG_SOURCE_TAG,
        ..h
    };
    assert_eq!(
        refused(&h, payload.bytes()),
        (ErrorCode::SectionsOverlap, Field::SourceImage, 0)
    );
    let (h, payload) = tagged(Some(tag), None);
    let h = RequestHeader {
        flags: h.flags | FLAG_TARGET_TAG,
        ..h
    };
    // Both flags with the target's half written as zero: a zero tag is a tag (id 0, hash 0).
    let valid = validate_request(&h, payload.bytes(), &Limits::default()).expect("valid");
    assert_eq!(valid.target_tag, Some(FrameTag::default()));
}
