//! The COLMAP database read back through plain SQLite: schema, blob layouts, pair ids and
//! swapping, resume and refusals.
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use common::{colmap_bits, mat_bits, scratch_dir, write_scene};
use rusqlite::{Connection, OptionalExtension};
use unicorrn_sfm::{
    COLMAP_SCHEMA_VERSION, Camera, ColmapDatabase, Mat3, RelativePose, SfmError, TwoViewConfig,
    TwoViewGeometry, pair_id,
};

fn u32s(blob: &[u8]) -> Vec<u32> {
    blob.chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn f64s(blob: &[u8]) -> Vec<f64> {
    blob.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn pairs_of(v: Vec<u32>) -> Vec<[u32; 2]> {
    v.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

#[test]
fn the_scene_reads_back_exactly() {
    let dir = scratch_dir("colmap-scene");
    let scene = write_scene(&dir);
    let conn = Connection::open(&scene.database).unwrap();

    let version: i32 = conn
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, COLMAP_SCHEMA_VERSION);
    let mut tables: Vec<String> = conn
        .prepare(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name != 'sqlite_sequence'",
        )
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    tables.sort();
    assert_eq!(
        tables,
        [
            "cameras",
            "descriptors",
            "images",
            "keypoints",
            "matches",
            "two_view_geometries"
        ]
    );

    for image in &scene.images {
        let (id, camera_id): (u32, u32) = conn
            .query_row(
                "SELECT image_id, camera_id FROM images WHERE name = ?1",
                [image.name],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .unwrap();
        assert_eq!(id, image.id);
        let (model, width, height, params, prior): (i64, i64, i64, Vec<u8>, bool) = conn
            .query_row(
                "SELECT model, width, height, params, prior_focal_length FROM cameras \
                 WHERE camera_id = ?1",
                [camera_id],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)),
            )
            .unwrap();
        let c = &image.camera;
        assert_eq!(
            (model, width, height, prior),
            (
                c.model.id(),
                c.width as i64,
                c.height as i64,
                c.prior_focal_length
            )
        );
        assert_eq!(f64s(&params), c.params);

        let (rows, cols, data): (i64, i64, Vec<u8>) = conn
            .query_row(
                "SELECT rows, cols, data FROM keypoints WHERE image_id = ?1",
                [id],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!((rows, cols), (image.keypoints.len() as i64, 2));
        assert_eq!(
            pairs_of(u32s(&data)),
            colmap_bits(&image.keypoints),
            "{}",
            image.name
        );
    }

    for pair in &scene.pairs {
        let (id0, id1) = (scene.image(pair.name0).id, scene.image(pair.name1).id);
        let swapped = id0 > id1;
        let oriented = |m: &[[u32; 2]]| -> Vec<[u32; 2]> {
            m.iter()
                .map(|&[a, b]| if swapped { [b, a] } else { [a, b] })
                .collect()
        };
        let (rows, cols, data): (i64, i64, Vec<u8>) = conn
            .query_row(
                "SELECT rows, cols, data FROM matches WHERE pair_id = ?1",
                [pair_id(id0, id1) as i64],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!((rows, cols), (pair.matches.len() as i64, 2));
        assert_eq!(pairs_of(u32s(&data)), oriented(&pair.matches));

        type Row = (
            i64,
            Option<Vec<u8>>,
            i64,
            Option<Vec<u8>>,
            Option<Vec<u8>>,
            Option<Vec<u8>>,
            Option<Vec<u8>>,
            Option<Vec<u8>>,
        );
        let row: Option<Row> = conn
            .query_row(
                "SELECT rows, data, config, F, E, H, qvec, tvec FROM two_view_geometries \
                 WHERE pair_id = ?1",
                [pair_id(id0, id1) as i64],
                |r| {
                    Ok((
                        r.get(0)?,
                        r.get(1)?,
                        r.get(2)?,
                        r.get(3)?,
                        r.get(4)?,
                        r.get(5)?,
                        r.get(6)?,
                        r.get(7)?,
                    ))
                },
            )
            .optional()
            .unwrap();
        let Some(g) = &pair.geometry else {
            assert!(row.is_none());
            continue;
        };
        let (rows, data, config, f, e, h, qvec, tvec) = row.unwrap();
        assert_eq!(rows, g.inlier_matches.len() as i64);
        assert_eq!(
            pairs_of(u32s(&data.unwrap_or_default())),
            oriented(&g.inlier_matches)
        );
        assert_eq!(config, g.config.code());
        let transposed =
            |m: &Mat3| -> Mat3 { core::array::from_fn(|i| core::array::from_fn(|j| m[j][i])) };
        let expect_f = g.f.map(|m| if swapped { transposed(&m) } else { m });
        let bits = |b: Option<Vec<u8>>| {
            b.map(|b| f64s(&b).iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        };
        assert_eq!(bits(f), expect_f.as_ref().map(mat_bits));
        if !swapped {
            assert_eq!(bits(e), g.e.as_ref().map(mat_bits));
            assert_eq!(bits(h), g.h.as_ref().map(mat_bits));
            let pose = g.cam2_from_cam1.unwrap();
            assert_eq!(f64s(&qvec.unwrap()), pose.qvec);
            assert_eq!(f64s(&tvec.unwrap()), pose.tvec);
        } else {
            assert_eq!((e, h, qvec, tvec), (None, None, None, None));
        }
    }
}

#[test]
fn a_pair_given_in_decreasing_id_order_is_stored_inverted() {
    let dir = scratch_dir("colmap-swap");
    let path = dir.join("db.db");
    let mut db = ColmapDatabase::create(&path).unwrap();
    let cam = db
        .add_camera(&Camera::simple_radial_default(100, 80))
        .unwrap();
    let a = db.add_image("a", cam).unwrap();
    let b = db.add_image("b", cam).unwrap();
    db.set_keypoints(a, &[[1.0, 2.0], [3.0, 4.0]]).unwrap();
    db.set_keypoints(b, &[[5.0, 6.0], [7.0, 8.0], [9.0, 10.0]])
        .unwrap();
    let h: Mat3 = [[2.0, 0.0, 1.0], [0.0, 4.0, -2.0], [0.0, 0.0, 1.0]];
    let s = 0.5_f64.sqrt();
    let geometry = TwoViewGeometry {
        config: TwoViewConfig::Planar,
        inlier_matches: vec![[2, 0], [0, 1]],
        f: None,
        e: None,
        h: Some(h),
        cam2_from_cam1: Some(RelativePose {
            qvec: [s, 0.0, 0.0, s],
            tvec: [1.0, 2.0, 3.0],
        }),
    };
    // (b, a): b has the higher id.
    db.add_matches(b, a, &[[2, 0], [0, 1]]).unwrap();
    db.add_two_view_geometry(b, a, &geometry).unwrap();
    db.finish().unwrap();

    let conn = Connection::open(&path).unwrap();
    type Blobs = (Vec<u8>, Vec<u8>, Vec<u8>, Vec<u8>, Vec<u8>);
    let (m, inl, hb, q, t): Blobs = conn
        .query_row(
            "SELECT matches.data, g.data, g.H, g.qvec, g.tvec FROM matches \
             JOIN two_view_geometries g ON g.pair_id = matches.pair_id WHERE matches.pair_id = ?1",
            [pair_id(a, b) as i64],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)),
        )
        .unwrap();
    assert_eq!(u32s(&m), [0, 2, 1, 0]);
    assert_eq!(u32s(&inl), [0, 2, 1, 0]);
    // H⁻¹ of a diagonal-plus-translation homography is exact in binary.
    assert_eq!(f64s(&hb), [0.5, 0.0, -0.5, 0.0, 0.25, 0.5, 0.0, 0.0, 1.0]);
    let q = f64s(&q);
    let t = f64s(&t);
    let expect_q = [s, 0.0, 0.0, -s];
    let expect_t = [-2.0, 1.0, -3.0];
    for (x, y) in q.iter().chain(&t).zip(expect_q.iter().chain(&expect_t)) {
        assert!((x - y).abs() < 1e-12, "{q:?} {t:?}");
    }
}

#[test]
fn a_database_resumes_where_it_stopped() {
    let dir = scratch_dir("colmap-resume");
    let scene = write_scene(&dir);
    let mut db = ColmapDatabase::open_existing(&scene.database).unwrap();
    let mut expected: Vec<(String, String)> = scene
        .pairs
        .iter()
        .map(|p| {
            let (i0, i1) = (scene.image(p.name0), scene.image(p.name1));
            let ((_, n0), (_, n1)) = if i0.id < i1.id {
                ((i0.id, i0.name), (i1.id, i1.name))
            } else {
                ((i1.id, i1.name), (i0.id, i0.name))
            };
            (n0.to_string(), n1.to_string())
        })
        .collect();
    expected.sort_by_key(|(a, b)| pair_id(db.image_id(a).unwrap(), db.image_id(b).unwrap()));
    assert_eq!(db.matched_pairs().unwrap(), expected);
    for image in &scene.images {
        assert_eq!(db.image_id(image.name), Some(image.id));
        let back = db.keypoints(image.id).unwrap();
        let f32ed: Vec<[f64; 2]> = image
            .keypoints
            .iter()
            .map(|&[x, y]| [f64::from(x as f32), f64::from(y as f32)])
            .collect();
        assert_eq!(back, f32ed);
    }
    // One more image and pair, then the new pair is listed too.
    let cam = db
        .add_camera(&Camera::pinhole(10, 10, 5.0, 5.0, 5.0, 5.0))
        .unwrap();
    let d = db.add_image("d.jpg", cam).unwrap();
    db.set_keypoints(d, &[[1.5, 1.5]]).unwrap();
    let a = db.image_id("a.jpg").unwrap();
    db.add_matches(d, a, &[[0, 0]]).unwrap();
    assert!(
        matches!(
            db.add_matches(a, d, &[[0, 0]]),
            Err(SfmError::Sqlite { .. })
        ),
        "a pair is written once, in either order"
    );
    db.finish().unwrap();
    let db = ColmapDatabase::open_existing(&scene.database).unwrap();
    let pairs = db.matched_pairs().unwrap();
    assert_eq!(pairs.len(), expected.len() + 1);
    assert!(pairs.contains(&("a.jpg".to_string(), "d.jpg".to_string())));
}

#[test]
fn refusals_name_what_was_refused() {
    let dir = scratch_dir("colmap-refusals");
    let path = dir.join("db.db");
    let mut db = ColmapDatabase::create(&path).unwrap();
    assert!(matches!(
        ColmapDatabase::create(&path),
        Err(SfmError::AlreadyExists { .. })
    ));
    let bad = Camera {
        params: vec![1.0],
        ..Camera::pinhole(10, 10, 1.0, 1.0, 5.0, 5.0)
    };
    let e = db.add_camera(&bad).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the PINHOLE camera model takes 4 parameters, not 1"
    );
    assert!(matches!(
        db.add_camera(&Camera::simple_radial_default(0, 10)),
        Err(SfmError::CameraSize { .. })
    ));
    let cam = db
        .add_camera(&Camera::simple_radial_default(10, 10))
        .unwrap();
    assert!(matches!(
        db.add_image("x", cam + 1),
        Err(SfmError::UnknownId { what: "camera", .. })
    ));
    let a = db.add_image("a.jpg", cam).unwrap();
    let b = db.add_image("b.jpg", cam).unwrap();
    assert!(matches!(
        db.add_image("a.jpg", cam),
        Err(SfmError::DuplicateImage { .. })
    ));
    assert!(matches!(
        db.add_matches(a, a, &[]),
        Err(SfmError::SelfPair { .. })
    ));
    let e = db.set_keypoints(a, &[[1.0, 1.0], [1e39, 0.0]]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "image \"a.jpg\": keypoint 1 at (1000000000000000000000000000000000000000, 0) is not finite in float32"
    );
    db.set_keypoints(a, &[[1.0, 1.0]]).unwrap();
    let e = db.add_matches(a, b, &[[1, 0]]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "pair a.jpg ↔ b.jpg: keypoint 1 of \"a.jpg\" does not exist (it has 1)"
    );
    db.add_matches(a, b, &[[0, 4]]).unwrap();
    // b's keypoints must cover index 4.
    let e = db.set_keypoints(b, &[[0.0, 0.0]]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "pair a.jpg ↔ b.jpg: keypoint 4 of \"b.jpg\" does not exist (it has 1)"
    );
    let singular = TwoViewGeometry {
        config: TwoViewConfig::Planar,
        inlier_matches: vec![],
        f: None,
        e: None,
        h: Some([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]),
        cam2_from_cam1: None,
    };
    assert!(matches!(
        db.add_two_view_geometry(b, a, &singular),
        Err(SfmError::InvalidValue { .. })
    ));
    // b has matches but no keypoints: nothing is committed.
    let e = db.finish().unwrap_err();
    assert_eq!(
        e.to_string(),
        "image \"b.jpg\": it has matches but no keypoints"
    );
    let conn = Connection::open(&path).unwrap();
    let images: i64 = conn
        .query_row(
            "SELECT COUNT(*) FROM sqlite_master WHERE name = 'images'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(images, 0, "the failed transaction left no table behind");
    assert!(matches!(
        ColmapDatabase::open_existing(dir.join("missing.db")),
        Err(SfmError::Malformed { .. })
    ));
}

#[test]
fn dropping_without_finish_rolls_back_and_the_empty_file_resumes() {
    let dir = scratch_dir("colmap-drop");
    let path = dir.join("db.db");
    {
        let mut db = ColmapDatabase::create(&path).unwrap();
        db.add_camera(&Camera::simple_radial_default(10, 10))
            .unwrap();
    }
    // Nothing of the run is kept, not even the schema: the file is empty.
    let conn = Connection::open(&path).unwrap();
    let objects: i64 = conn
        .query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))
        .unwrap();
    assert_eq!(objects, 0);
    drop(conn);
    // A resumed run takes it as the new database it was: the schema, then what it adds.
    let mut db = ColmapDatabase::open_existing(&path).unwrap();
    let camera = db
        .add_camera(&Camera::simple_radial_default(10, 10))
        .unwrap();
    db.finish().unwrap();
    let conn = Connection::open(&path).unwrap();
    let version: i32 = conn
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, COLMAP_SCHEMA_VERSION);
    let cameras: i64 = conn
        .query_row("SELECT count(*) FROM cameras", [], |r| r.get(0))
        .unwrap();
    assert_eq!((cameras, camera), (1, 1));
    // A database of something else is still refused.
    let other = dir.join("other.db");
    Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE notes (x INTEGER);")
        .unwrap();
    let e = ColmapDatabase::open_existing(&other).err().unwrap();
    assert!(e.to_string().contains("not a COLMAP database"), "{e}");
}
