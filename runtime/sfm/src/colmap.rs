//! A COLMAP database: cameras, images, keypoints, matches and two-view geometries.
//!
//! The schema is the one COLMAP 3.8 creates (`src/base/database.cc` at tag 3.8), with
//! `PRAGMA user_version = 3800`, COLMAP 3.8's own number. COLMAP 3.8 reads it as its own;
//! COLMAP 3.12 and later (and pycolmap built on them) read it as a database from before
//! rigs and frames: opening it adds their tables (`rigs`, `rig_sensors`, `frames`,
//! `frame_data`, `pose_priors`), the new columns (`two_view_geometries.camera1/camera2`,
//! `descriptors.type`) and raises `user_version`, and its reconstruction makes one trivial
//! rig per camera and one frame per image (`DatabaseCache`). The newer schema the other way
//! round is not read by 3.8, whose `images` rows carry seven pose-prior columns that the
//! newer `images` table no longer has.
//!
//! Blob layouts (little-endian, as COLMAP `memcpy`s them on the machines it runs on):
//! keypoints `rows × 2` float32 `(x, y)`; matches and inlier matches `rows × 2` uint32
//! (`idx1, idx2`); camera params float64; F, E and H 3×3 float64 row-major; `qvec` 4
//! float64 `(w, x, y, z)` and `tvec` 3 float64, the pose of camera 2 from camera 1. A pair is
//! stored once, under [`pair_id`] of its ids in increasing order; a pair given as
//! `(id1, id2)` with `id1 > id2` is stored swapped, as COLMAP's own writer does: match
//! columns exchanged, F and E transposed, H inverted and the pose inverted.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OptionalExtension, params};

use crate::SfmError;
use crate::error::pair_label;

/// What COLMAP's keypoints are shifted by from the pipelines' frame: nothing, both put
/// x = 0 at the image's left edge and pixel `j`'s centre at `j + 0.5`.
pub const COLMAP_PIXEL_OFFSET: f64 = 0.0;

/// `PRAGMA user_version` of the databases written here: COLMAP 3.8's version number.
pub const COLMAP_SCHEMA_VERSION: i32 = 3800;

/// COLMAP's `kMaxNumImages` (`i32::MAX`): image ids lie below it, and pair ids are
/// `id1 · MAX_NUM_IMAGES + id2`.
pub const MAX_NUM_IMAGES: u64 = 2_147_483_647;

/// COLMAP's pair id of two images, whatever their order: `min · 2147483647 + max`.
pub fn pair_id(image_id1: u32, image_id2: u32) -> u64 {
    let (a, b) = (image_id1.min(image_id2), image_id1.max(image_id2));
    u64::from(a) * MAX_NUM_IMAGES + u64::from(b)
}

/// The two image ids of a pair id, in increasing order; `None` when it is not one.
pub fn pair_id_to_images(pair_id: u64) -> Option<(u32, u32)> {
    let b = u32::try_from(pair_id % MAX_NUM_IMAGES).ok()?;
    let a = u32::try_from(pair_id / MAX_NUM_IMAGES).ok()?;
    Some((a, b))
}

/// A COLMAP camera model (the id is the one in `src/colmap/sensor/models.h`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraModel {
    /// `SIMPLE_PINHOLE` (id 0): f, cx, cy.
    SimplePinhole,
    /// `PINHOLE` (id 1): fx, fy, cx, cy.
    Pinhole,
    /// `SIMPLE_RADIAL` (id 2): f, cx, cy, k.
    SimpleRadial,
    /// `RADIAL` (id 3): f, cx, cy, k1, k2.
    Radial,
    /// `OPENCV` (id 4): fx, fy, cx, cy, k1, k2, p1, p2.
    OpenCv,
}

impl CameraModel {
    /// COLMAP's model id.
    pub fn id(self) -> i64 {
        match self {
            Self::SimplePinhole => 0,
            Self::Pinhole => 1,
            Self::SimpleRadial => 2,
            Self::Radial => 3,
            Self::OpenCv => 4,
        }
    }

    /// COLMAP's model name.
    pub fn name(self) -> &'static str {
        match self {
            Self::SimplePinhole => "SIMPLE_PINHOLE",
            Self::Pinhole => "PINHOLE",
            Self::SimpleRadial => "SIMPLE_RADIAL",
            Self::Radial => "RADIAL",
            Self::OpenCv => "OPENCV",
        }
    }

    /// How many parameters the model takes.
    pub fn num_params(self) -> usize {
        match self {
            Self::SimplePinhole => 3,
            Self::Pinhole | Self::SimpleRadial => 4,
            Self::Radial => 5,
            Self::OpenCv => 8,
        }
    }
}

/// A camera as COLMAP stores it. Principal points are in COLMAP's pixel frame (the image
/// centre is `(width / 2, height / 2)`).
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The model.
    pub model: CameraModel,
    /// Width in pixels.
    pub width: u64,
    /// Height in pixels.
    pub height: u64,
    /// The model's parameters, in COLMAP's order.
    pub params: Vec<f64>,
    /// Whether the focal length is known (COLMAP then trusts it when it initialises).
    pub prior_focal_length: bool,
}

impl Camera {
    /// A `PINHOLE` camera of known intrinsics.
    pub fn pinhole(width: u64, height: u64, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            model: CameraModel::Pinhole,
            width,
            height,
            params: vec![fx, fy, cx, cy],
            prior_focal_length: true,
        }
    }

    /// The camera COLMAP's feature extractor makes for an image of unknown intrinsics:
    /// `SIMPLE_RADIAL` with f = 1.2 · max(width, height), the principal point at the image
    /// centre, k = 0, and no focal-length prior.
    pub fn simple_radial_default(width: u64, height: u64) -> Self {
        let (w, h) = (width as f64, height as f64);
        Self {
            model: CameraModel::SimpleRadial,
            width,
            height,
            params: vec![1.2 * w.max(h), w / 2.0, h / 2.0, 0.0],
            prior_focal_length: false,
        }
    }
}

/// COLMAP's `TwoViewGeometry::ConfigurationType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TwoViewConfig {
    /// 0: not estimated.
    Undefined,
    /// 1: too few inliers or a degenerate configuration.
    Degenerate,
    /// 2: essential matrix (known intrinsics).
    Calibrated,
    /// 3: fundamental matrix only.
    Uncalibrated,
    /// 4: a plane (homography with translation).
    Planar,
    /// 5: a pure rotation.
    Panoramic,
    /// 6: planar or panoramic.
    PlanarOrPanoramic,
    /// 7: a watermark (matches at the image borders, identity homography).
    Watermark,
    /// 8: several models.
    Multiple,
}

impl TwoViewConfig {
    /// The integer COLMAP stores.
    pub fn code(self) -> i64 {
        match self {
            Self::Undefined => 0,
            Self::Degenerate => 1,
            Self::Calibrated => 2,
            Self::Uncalibrated => 3,
            Self::Planar => 4,
            Self::Panoramic => 5,
            Self::PlanarOrPanoramic => 6,
            Self::Watermark => 7,
            Self::Multiple => 8,
        }
    }
}

/// A relative pose: camera 2 from camera 1, `x₂ = R(q)·x₁ + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelativePose {
    /// The rotation as a unit quaternion `(w, x, y, z)`.
    pub qvec: [f64; 4],
    /// The translation.
    pub tvec: [f64; 3],
}

/// A 3×3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// A verified pair, as COLMAP's `two_view_geometries` row holds it. Everything is for the
/// pair in the order it is given to [`ColmapDatabase::add_two_view_geometry`] (image 1
/// first) and in COLMAP's pixel frame: `x₂ᵀ F x₁ = 0`, `x₂ ~ H x₁`.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoViewGeometry {
    /// The kind of geometry.
    pub config: TwoViewConfig,
    /// The inlier matches, `[keypoint of image 1, keypoint of image 2]`.
    pub inlier_matches: Vec<[u32; 2]>,
    /// The fundamental matrix, if estimated (NULL otherwise).
    pub f: Option<Mat3>,
    /// The essential matrix, if estimated.
    pub e: Option<Mat3>,
    /// The homography, if estimated.
    pub h: Option<Mat3>,
    /// The relative pose, if estimated.
    pub cam2_from_cam1: Option<RelativePose>,
}

struct ImageEntry {
    name: String,
    /// Keypoints written, if any.
    keypoints: Option<usize>,
    /// The largest keypoint index a match written in this session uses, and its pair.
    max_index: Option<(u32, String)>,
}

/// A COLMAP database being written, inside one transaction from `create` or
/// `open_existing` to [`ColmapDatabase::finish`]; dropping it without `finish` rolls
/// everything back.
///
/// Keypoints are expected in the pipelines' pixel frame (x = 0 the left edge of the image,
/// pixel `j`'s centre at `j + 0.5`), which is COLMAP's own: they are stored unchanged
/// ([`COLMAP_PIXEL_OFFSET`]).
pub struct ColmapDatabase {
    conn: Connection,
    path: PathBuf,
    cameras: HashSet<u32>,
    images: HashMap<u32, ImageEntry>,
    names: HashMap<String, u32>,
}

const SCHEMA: &str = "
CREATE TABLE cameras (
    camera_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    model INTEGER NOT NULL,
    width INTEGER NOT NULL,
    height INTEGER NOT NULL,
    params BLOB,
    prior_focal_length INTEGER NOT NULL);
CREATE TABLE images (
    image_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    name TEXT NOT NULL UNIQUE,
    camera_id INTEGER NOT NULL,
    prior_qw REAL, prior_qx REAL, prior_qy REAL, prior_qz REAL,
    prior_tx REAL, prior_ty REAL, prior_tz REAL,
    CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),
    FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));
CREATE UNIQUE INDEX index_name ON images(name);
CREATE TABLE keypoints (
    image_id INTEGER PRIMARY KEY NOT NULL,
    rows INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    data BLOB,
    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE descriptors (
    image_id INTEGER PRIMARY KEY NOT NULL,
    rows INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    data BLOB,
    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE matches (
    pair_id INTEGER PRIMARY KEY NOT NULL,
    rows INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    data BLOB);
CREATE TABLE two_view_geometries (
    pair_id INTEGER PRIMARY KEY NOT NULL,
    rows INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    data BLOB,
    config INTEGER NOT NULL,
    F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB);
";

impl ColmapDatabase {
    /// A new, empty database at `path` with COLMAP 3.8's schema.
    ///
    /// # Errors
    /// [`SfmError::AlreadyExists`] when `path` exists; [`SfmError::Sqlite`].
    pub fn create(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = path.as_ref().to_path_buf();
        if path.exists() {
            return Err(SfmError::AlreadyExists { path });
        }
        let conn = Connection::open(&path).map_err(|e| sql(&path, "creating the database", e))?;
        let db = Self::over(conn, path);
        // The schema and its version are part of the one transaction: a run that stops
        // before `finish` leaves an empty file.
        db.conn
            .execute_batch(&format!(
                "BEGIN;{SCHEMA}PRAGMA user_version = {COLMAP_SCHEMA_VERSION};"
            ))
            .map_err(|e| db.sql("creating the tables", e))?;
        Ok(db)
    }

    /// An existing database (one this crate or COLMAP wrote), to add to: a resumed run. The
    /// empty file a run stopped before [`finish`](Self::finish) leaves gets the schema, as
    /// [`create`](Self::create) would have written it.
    ///
    /// # Errors
    /// [`SfmError::Malformed`] when a table COLMAP needs is missing;
    /// [`SfmError::Sqlite`].
    pub fn open_existing(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(SfmError::Malformed {
                path,
                problem: "no such database file".into(),
            });
        }
        let conn = Connection::open(&path).map_err(|e| sql(&path, "opening the database", e))?;
        let mut db = Self::over(conn, path);
        db.conn
            .execute_batch("BEGIN")
            .map_err(|e| db.sql("starting a transaction", e))?;
        // A file with no schema at all is what a run stopped before `finish` leaves (the
        // schema is part of its one transaction): it is taken as the new database it was.
        let objects: i64 = db
            .conn
            .query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))
            .map_err(|e| db.sql("reading the schema", e))?;
        if objects == 0 {
            db.conn
                .execute_batch(&format!(
                    "{SCHEMA}PRAGMA user_version = {COLMAP_SCHEMA_VERSION};"
                ))
                .map_err(|e| db.sql("creating the tables", e))?;
            return Ok(db);
        }
        for table in [
            "cameras",
            "images",
            "keypoints",
            "matches",
            "two_view_geometries",
        ] {
            let found: Option<i64> = db
                .conn
                .query_row(
                    "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
                    [table],
                    |r| r.get(0),
                )
                .optional()
                .map_err(|e| db.sql("reading the schema", e))?;
            if found.is_none() {
                return Err(SfmError::Malformed {
                    path: db.path,
                    problem: format!("not a COLMAP database: no table {table:?}"),
                });
            }
        }
        db.load()?;
        Ok(db)
    }

    /// A database over an open connection, knowing nothing of its rows yet.
    fn over(conn: Connection, path: PathBuf) -> Self {
        Self {
            conn,
            path,
            cameras: HashSet::new(),
            images: HashMap::new(),
            names: HashMap::new(),
        }
    }

    fn load(&mut self) -> Result<(), SfmError> {
        let ids = |r: &rusqlite::Row<'_>, i: usize| -> rusqlite::Result<u32> { r.get(i) };
        let cameras = self
            .conn
            .prepare("SELECT camera_id FROM cameras")
            .and_then(|mut s| {
                s.query_map([], |r| ids(r, 0))?
                    .collect::<Result<Vec<_>, _>>()
            })
            .map_err(|e| self.sql("reading the cameras", e))?;
        self.cameras.extend(cameras);
        let images = self
            .conn
            .prepare(
                "SELECT images.image_id, images.name, keypoints.rows FROM images \
                 LEFT JOIN keypoints ON images.image_id = keypoints.image_id",
            )
            .and_then(|mut s| {
                s.query_map([], |r| {
                    Ok((
                        ids(r, 0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, Option<i64>>(2)?,
                    ))
                })?
                .collect::<Result<Vec<_>, _>>()
            })
            .map_err(|e| self.sql("reading the images", e))?;
        for (id, name, rows) in images {
            let keypoints =
                rows.map(usize::try_from)
                    .transpose()
                    .map_err(|_| SfmError::Malformed {
                        path: self.path.clone(),
                        problem: format!("image {name:?}: a negative keypoint count"),
                    })?;
            self.names.insert(name.clone(), id);
            self.images.insert(
                id,
                ImageEntry {
                    name,
                    keypoints,
                    max_index: None,
                },
            );
        }
        Ok(())
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Adds a camera; returns its id.
    ///
    /// # Errors
    /// [`SfmError::CameraParams`] when the parameters do not fit the model or are not
    /// finite; [`SfmError::CameraSize`]; [`SfmError::Sqlite`].
    pub fn add_camera(&mut self, camera: &Camera) -> Result<u32, SfmError> {
        let model = camera.model;
        if camera.params.len() != model.num_params() || !camera.params.iter().all(|p| p.is_finite())
        {
            return Err(SfmError::CameraParams {
                model: model.name(),
                expected: model.num_params(),
                got: camera.params.len(),
            });
        }
        let size = |v: u64| i64::try_from(v).ok().filter(|&v| v > 0);
        let (Some(w), Some(h)) = (size(camera.width), size(camera.height)) else {
            return Err(SfmError::CameraSize {
                width: camera.width,
                height: camera.height,
            });
        };
        self.conn
            .execute(
                "INSERT INTO cameras (model, width, height, params, prior_focal_length) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![
                    model.id(),
                    w,
                    h,
                    f64_blob(camera.params.iter().copied()),
                    i64::from(camera.prior_focal_length)
                ],
            )
            .map_err(|e| self.sql("adding a camera", e))?;
        let id = self.last_id("camera")?;
        self.cameras.insert(id);
        Ok(id)
    }

    /// Adds an image of camera `camera_id`; returns its id.
    ///
    /// # Errors
    /// [`SfmError::DuplicateImage`]; [`SfmError::UnknownId`] for a camera it does not hold;
    /// [`SfmError::Sqlite`].
    pub fn add_image(&mut self, name: &str, camera_id: u32) -> Result<u32, SfmError> {
        if self.names.contains_key(name) {
            return Err(SfmError::DuplicateImage { name: name.into() });
        }
        if !self.cameras.contains(&camera_id) {
            return Err(SfmError::UnknownId {
                what: "camera",
                id: camera_id,
            });
        }
        self.conn
            .prepare_cached("INSERT INTO images (name, camera_id) VALUES (?1, ?2)")
            .and_then(|mut st| st.execute(params![name, camera_id]))
            .map_err(|e| self.sql(&format!("adding the image {name:?}"), e))?;
        let id = self.last_id("image")?;
        self.names.insert(name.into(), id);
        self.images.insert(
            id,
            ImageEntry {
                name: name.into(),
                keypoints: None,
                max_index: None,
            },
        );
        Ok(id)
    }

    /// The id of the image called `name`, if the database holds it.
    pub fn image_id(&self, name: &str) -> Option<u32> {
        self.names.get(name).copied()
    }

    /// Writes (or replaces) the keypoints of an image, in the pipelines' pixel frame (which
    /// is COLMAP's), as float32.
    ///
    /// # Errors
    /// [`SfmError::UnknownId`]; [`SfmError::InvalidValue`] for a position that is not
    /// finite in f32; [`SfmError::KeypointIndex`] when a match written before uses a
    /// keypoint past the new list; [`SfmError::Sqlite`].
    pub fn set_keypoints(&mut self, image_id: u32, keypoints: &[[f64; 2]]) -> Result<(), SfmError> {
        let entry = self.images.get(&image_id).ok_or(SfmError::UnknownId {
            what: "image",
            id: image_id,
        })?;
        if let Some((index, pair)) = &entry.max_index
            && *index as usize >= keypoints.len()
        {
            return Err(SfmError::KeypointIndex {
                pair: pair.clone(),
                image: entry.name.clone(),
                index: *index,
                count: keypoints.len(),
            });
        }
        let mut blob = Vec::with_capacity(keypoints.len() * 8);
        for (i, &[x, y]) in keypoints.iter().enumerate() {
            let (fx, fy) = (
                (x + COLMAP_PIXEL_OFFSET) as f32,
                (y + COLMAP_PIXEL_OFFSET) as f32,
            );
            if !(fx.is_finite() && fy.is_finite()) {
                return Err(SfmError::InvalidValue {
                    owner: format!("image {:?}", entry.name),
                    problem: format!("keypoint {i} at ({x}, {y}) is not finite in float32"),
                });
            }
            blob.extend_from_slice(&fx.to_le_bytes());
            blob.extend_from_slice(&fy.to_le_bytes());
        }
        let rows = i64::try_from(keypoints.len()).map_err(|_| SfmError::TooManyKeypoints)?;
        let name = entry.name.clone();
        self.conn
            .execute(
                "INSERT OR REPLACE INTO keypoints (image_id, rows, cols, data) \
                 VALUES (?1, ?2, 2, ?3)",
                params![image_id, rows, blob],
            )
            .map_err(|e| self.sql(&format!("writing the keypoints of {name:?}"), e))?;
        if let Some(entry) = self.images.get_mut(&image_id) {
            entry.keypoints = Some(keypoints.len());
        }
        Ok(())
    }

    /// The keypoints of an image as stored (to rebuild its keypoint set when resuming);
    /// empty when none were written.
    ///
    /// # Errors
    /// [`SfmError::UnknownId`]; [`SfmError::Malformed`] for a blob that is not
    /// `rows × cols` float32 with `cols` 2, 4 or 6 (the first two are x and y);
    /// [`SfmError::Sqlite`].
    pub fn keypoints(&self, image_id: u32) -> Result<Vec<[f64; 2]>, SfmError> {
        let entry = self.images.get(&image_id).ok_or(SfmError::UnknownId {
            what: "image",
            id: image_id,
        })?;
        let row: Option<(i64, i64, Vec<u8>)> = self
            .conn
            .query_row(
                "SELECT rows, cols, data FROM keypoints WHERE image_id = ?1",
                [image_id],
                |r| {
                    Ok((
                        r.get(0)?,
                        r.get(1)?,
                        r.get::<_, Option<Vec<u8>>>(2)?.unwrap_or_default(),
                    ))
                },
            )
            .optional()
            .map_err(|e| self.sql(&format!("reading the keypoints of {:?}", entry.name), e))?;
        let Some((rows, cols, data)) = row else {
            return Ok(Vec::new());
        };
        let bad = || SfmError::Malformed {
            path: self.path.clone(),
            problem: format!(
                "the keypoints of {:?} are not {rows} × {cols} float32 with 2, 4 or 6 columns",
                entry.name
            ),
        };
        let (rows, cols) = match (usize::try_from(rows), usize::try_from(cols)) {
            (Ok(r), Ok(c)) if matches!(c, 2 | 4 | 6) => (r, c),
            _ => return Err(bad()),
        };
        if rows.checked_mul(cols * 4) != Some(data.len()) {
            return Err(bad());
        }
        Ok(data
            .chunks_exact(cols * 4)
            .map(|row| {
                let at = |i: usize| {
                    f64::from(f32::from_le_bytes([
                        row[i],
                        row[i + 1],
                        row[i + 2],
                        row[i + 3],
                    ]))
                };
                [at(0) - COLMAP_PIXEL_OFFSET, at(4) - COLMAP_PIXEL_OFFSET]
            })
            .collect())
    }

    /// Writes the matches of a pair, `[keypoint of image 1, keypoint of image 2]`.
    ///
    /// # Errors
    /// [`SfmError::UnknownId`]; [`SfmError::SelfPair`]; [`SfmError::KeypointIndex`] for an
    /// index past an image's keypoints (when they are already written); [`SfmError::Sqlite`]
    /// (also when the pair was written before, in either order).
    pub fn add_matches(
        &mut self,
        image_id1: u32,
        image_id2: u32,
        matches: &[[u32; 2]],
    ) -> Result<(), SfmError> {
        let label = self.check_pair(image_id1, image_id2, matches)?;
        let (rows, blob) = match_blob(matches, image_id1 > image_id2)?;
        self.conn
            .prepare_cached(
                "INSERT INTO matches (pair_id, rows, cols, data) VALUES (?1, ?2, 2, ?3)",
            )
            .and_then(|mut st| st.execute(params![pair_key(image_id1, image_id2), rows, blob]))
            .map_err(|e| self.sql(&format!("writing the matches of {label}"), e))?;
        self.note_indices(image_id1, image_id2, matches, &label);
        Ok(())
    }

    /// Writes the verified geometry of a pair (see [`TwoViewGeometry`] for the order).
    ///
    /// # Errors
    /// As [`ColmapDatabase::add_matches`], and [`SfmError::InvalidValue`] for a non-finite
    /// matrix or pose, or a singular homography when the pair must be swapped.
    pub fn add_two_view_geometry(
        &mut self,
        image_id1: u32,
        image_id2: u32,
        geometry: &TwoViewGeometry,
    ) -> Result<(), SfmError> {
        let label = self.check_pair(image_id1, image_id2, &geometry.inlier_matches)?;
        let invalid = |problem: &str| SfmError::InvalidValue {
            owner: format!("two-view geometry of {label}"),
            problem: problem.into(),
        };
        let all_finite = |m: &Option<Mat3>| m.iter().flatten().flatten().all(|v| v.is_finite());
        if !(all_finite(&geometry.f) && all_finite(&geometry.e) && all_finite(&geometry.h)) {
            return Err(invalid("a matrix entry is not finite"));
        }
        if let Some(p) = &geometry.cam2_from_cam1 {
            let norm = p.qvec.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(p.tvec.iter().all(|v| v.is_finite()) && norm.is_finite() && norm > 0.0) {
                return Err(invalid("the pose is not finite or its quaternion is zero"));
            }
        }
        let swap = image_id1 > image_id2;
        let (f, e, h, pose) = if swap {
            let h = match geometry.h {
                Some(h) => Some(inverse(&h).ok_or_else(|| {
                    invalid("the homography is singular; the swapped pair needs its inverse")
                })?),
                None => None,
            };
            (
                geometry.f.map(|m| transpose(&m)),
                geometry.e.map(|m| transpose(&m)),
                h,
                geometry.cam2_from_cam1.map(|p| invert_pose(&p)),
            )
        } else {
            (geometry.f, geometry.e, geometry.h, geometry.cam2_from_cam1)
        };
        let (rows, blob) = match_blob(&geometry.inlier_matches, swap)?;
        let mat = |m: Option<Mat3>| m.map(|m| f64_blob(m.into_iter().flatten()));
        self.conn
            .prepare_cached(
                "INSERT INTO two_view_geometries \
                 (pair_id, rows, cols, data, config, F, E, H, qvec, tvec) \
                 VALUES (?1, ?2, 2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .and_then(|mut st| {
                st.execute(params![
                    pair_key(image_id1, image_id2),
                    rows,
                    blob,
                    geometry.config.code(),
                    mat(f),
                    mat(e),
                    mat(h),
                    pose.map(|p| f64_blob(p.qvec)),
                    pose.map(|p| f64_blob(p.tvec)),
                ])
            })
            .map_err(|e| self.sql(&format!("writing the two-view geometry of {label}"), e))?;
        self.note_indices(image_id1, image_id2, &geometry.inlier_matches, &label);
        Ok(())
    }

    /// The pairs that have matches, as image names (lower id first), sorted by pair id: what
    /// a resumed run skips.
    ///
    /// # Errors
    /// [`SfmError::Malformed`] for a pair id of an image the database does not hold;
    /// [`SfmError::Sqlite`].
    pub fn matched_pairs(&self) -> Result<Vec<(String, String)>, SfmError> {
        let ids = self
            .conn
            .prepare("SELECT pair_id FROM matches ORDER BY pair_id")
            .and_then(|mut s| {
                s.query_map([], |r| r.get::<_, i64>(0))?
                    .collect::<Result<Vec<_>, _>>()
            })
            .map_err(|e| self.sql("reading the matched pairs", e))?;
        ids.into_iter()
            .map(|id| {
                let pair = u64::try_from(id).ok().and_then(pair_id_to_images);
                let name = |i: u32| self.images.get(&i).map(|e| e.name.clone());
                match pair.and_then(|(a, b)| Some((name(a)?, name(b)?))) {
                    Some(names) => Ok(names),
                    None => Err(SfmError::Malformed {
                        path: self.path.clone(),
                        problem: format!("the matches' pair id {id} names no two images"),
                    }),
                }
            })
            .collect()
    }

    /// Commits everything written since `create` / `open_existing`.
    ///
    /// # Errors
    /// [`SfmError::InvalidValue`] when an image has matches but no keypoints (nothing is
    /// committed then); [`SfmError::Sqlite`].
    pub fn finish(self) -> Result<(), SfmError> {
        let mut missing: Vec<&str> = self
            .images
            .values()
            .filter(|e| e.max_index.is_some() && e.keypoints.is_none())
            .map(|e| e.name.as_str())
            .collect();
        missing.sort_unstable();
        if let Some(name) = missing.first() {
            return Err(SfmError::InvalidValue {
                owner: format!("image {name:?}"),
                problem: "it has matches but no keypoints".into(),
            });
        }
        self.conn
            .execute_batch("COMMIT")
            .map_err(|e| self.sql("committing", e))
    }

    fn check_pair(&self, id1: u32, id2: u32, matches: &[[u32; 2]]) -> Result<String, SfmError> {
        let entry = |id: u32| {
            self.images
                .get(&id)
                .ok_or(SfmError::UnknownId { what: "image", id })
        };
        let (a, b) = (entry(id1)?, entry(id2)?);
        if id1 == id2 {
            return Err(SfmError::SelfPair {
                image: a.name.clone(),
            });
        }
        let label = pair_label(&a.name, &b.name);
        for (side, image) in [(0, a), (1, b)] {
            if let (Some(count), Some(index)) =
                (image.keypoints, matches.iter().map(|m| m[side]).max())
                && index as usize >= count
            {
                return Err(SfmError::KeypointIndex {
                    pair: label,
                    image: image.name.clone(),
                    index,
                    count,
                });
            }
        }
        Ok(label)
    }

    fn note_indices(&mut self, id1: u32, id2: u32, matches: &[[u32; 2]], pair: &str) {
        for (side, id) in [(0, id1), (1, id2)] {
            let max = matches.iter().map(|m| m[side]).max();
            if let (Some(entry), Some(max)) = (self.images.get_mut(&id), max)
                && entry.max_index.as_ref().is_none_or(|(m, _)| max > *m)
            {
                entry.max_index = Some((max, pair.to_owned()));
            }
        }
    }

    fn last_id(&self, what: &'static str) -> Result<u32, SfmError> {
        let id = self.conn.last_insert_rowid();
        u32::try_from(id).map_err(|_| SfmError::Malformed {
            path: self.path.clone(),
            problem: format!("the new {what} id {id} does not fit COLMAP's u32 ids"),
        })
    }

    fn sql(&self, action: &str, source: rusqlite::Error) -> SfmError {
        sql(&self.path, action, source)
    }
}

fn sql(path: &Path, action: &str, source: rusqlite::Error) -> SfmError {
    SfmError::Sqlite {
        path: path.to_path_buf(),
        action: action.into(),
        source,
    }
}

/// SQLite's INTEGER is i64; every pair id fits (`< 2³¹ · 2³¹`).
fn pair_key(id1: u32, id2: u32) -> i64 {
    // pair_id < (2^32)·(2^31 - 1) + 2^32 < 2^63.
    pair_id(id1, id2) as i64
}

fn f64_blob(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values.into_iter().flat_map(f64::to_le_bytes).collect()
}

fn match_blob(matches: &[[u32; 2]], swap: bool) -> Result<(i64, Vec<u8>), SfmError> {
    let rows = i64::try_from(matches.len()).map_err(|_| SfmError::TooManyKeypoints)?;
    let mut blob = Vec::with_capacity(matches.len() * 8);
    for &[a, b] in matches {
        let (a, b) = if swap { (b, a) } else { (a, b) };
        blob.extend_from_slice(&a.to_le_bytes());
        blob.extend_from_slice(&b.to_le_bytes());
    }
    Ok((rows, blob))
}

fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

/// The inverse by the adjugate; `None` when singular (relative to the entries' scale).
fn inverse(m: &Mat3) -> Option<Mat3> {
    let cof = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = (0..3).map(|j| m[0][j] * cof(0, j)).sum::<f64>();
    let scale = m.iter().flatten().fold(0.0_f64, |a, v| a.max(v.abs()));
    if !(det.is_finite() && det.abs() > 1e-12 * scale.powi(3)) {
        return None;
    }
    Some(std::array::from_fn(|i| {
        std::array::from_fn(|j| cof(j, i) / det)
    }))
}

/// Camera 1 from camera 2: `q⁻¹` and `−R(q)ᵀ t`.
fn invert_pose(p: &RelativePose) -> RelativePose {
    let norm = p.qvec.iter().map(|v| v * v).sum::<f64>().sqrt();
    let [w, x, y, z] = p.qvec.map(|v| v / norm);
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    let t = p.tvec;
    RelativePose {
        qvec: [w, -x, -y, -z],
        tvec: std::array::from_fn(|i| -(r[0][i] * t[0] + r[1][i] * t[1] + r[2][i] * t[2])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_ids_are_colmaps() {
        assert_eq!(pair_id(1, 2), 2_147_483_649);
        assert_eq!(pair_id(2, 1), pair_id(1, 2));
        assert_eq!(pair_id_to_images(pair_id(7, 3)), Some((3, 7)));
    }

    #[test]
    fn inverse_and_pose_inversion_round_trip() {
        let h = [[2.0, 0.1, 3.0], [0.0, 1.5, -1.0], [0.001, 0.0, 1.0]];
        let back = inverse(&inverse(&h).expect("invertible")).expect("invertible");
        for (a, b) in h.iter().flatten().zip(back.iter().flatten()) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(inverse(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
        let s = 0.5_f64.sqrt();
        let p = RelativePose {
            qvec: [s, 0.0, 0.0, s],
            tvec: [1.0, 2.0, 3.0],
        };
        let q = invert_pose(&invert_pose(&p));
        for (a, b) in p
            .qvec
            .iter()
            .chain(&p.tvec)
            .zip(q.qvec.iter().chain(&q.tvec))
        {
            assert!((a - b).abs() < 1e-12);
        }
        // A 90° turn about z: t' = -Rᵀ t = -(2, -1, 3).
        let inv = invert_pose(&p);
        for (a, b) in inv.tvec.iter().zip([-2.0, 1.0, -3.0]) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
