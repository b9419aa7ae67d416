//! What the writers and readers refuse, naming the image, the pair or the file.

use std::fmt;
use std::path::PathBuf;

/// An SfM output could not be built, written or read.
#[derive(Debug)]
#[non_exhaustive]
pub enum SfmError {
    /// A keypoint merge radius that is not finite and positive.
    InvalidRadius {
        /// The radius given.
        radius: f64,
    },
    /// A NaN or infinite (or absurdly large) pixel position.
    NonFinitePosition {
        /// The position given.
        xy: [f64; 2],
    },
    /// A keypoint set or a match list would need an index past `u32::MAX`.
    TooManyKeypoints,
    /// Two lists that must have one entry each do not (matches and their scores).
    LengthMismatch {
        /// What the second list is.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// Camera parameters that do not fit the camera model.
    CameraParams {
        /// COLMAP's name of the model.
        model: &'static str,
        /// How many parameters the model takes.
        expected: usize,
        /// How many were given.
        got: usize,
    },
    /// A camera of zero width or height, or one too large for the database.
    CameraSize {
        /// The width given.
        width: u64,
        /// The height given.
        height: u64,
    },
    /// An image or camera id the database does not hold.
    UnknownId {
        /// `"image"` or `"camera"`.
        what: &'static str,
        /// The id.
        id: u32,
    },
    /// An image name added twice.
    DuplicateImage {
        /// The name.
        name: String,
    },
    /// A pair of an image with itself.
    SelfPair {
        /// The image.
        image: String,
    },
    /// A match refers to a keypoint the image does not have.
    KeypointIndex {
        /// The pair, as `name0 ↔ name1`.
        pair: String,
        /// The image whose keypoint is missing.
        image: String,
        /// The index.
        index: u32,
        /// How many keypoints the image has.
        count: usize,
    },
    /// A value that cannot be stored (a non-finite matrix entry, a singular homography
    /// that must be inverted to swap a pair, …).
    InvalidValue {
        /// The pair or image it belongs to.
        owner: String,
        /// What is wrong.
        problem: String,
    },
    /// `create` was asked for a path that already exists (resume with `open_existing`).
    AlreadyExists {
        /// The path.
        path: PathBuf,
    },
    /// A file that does not look like the output it is opened as.
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// SQLite refused an operation on the COLMAP database.
    Sqlite {
        /// The database file.
        path: PathBuf,
        /// What was being done (`"writing the matches of a.jpg ↔ b.jpg"`, …).
        action: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// libhdf5 refused an operation on an hloc file.
    #[cfg(feature = "hloc")]
    Hdf5 {
        /// The `.h5` file.
        path: PathBuf,
        /// What was being done.
        action: String,
        /// libhdf5's error.
        source: hdf5_metno::Error,
    },
}

impl fmt::Display for SfmError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidRadius { radius } => {
                write!(
                    f,
                    "the keypoint merge radius must be finite and positive, not {radius}"
                )
            }
            Self::NonFinitePosition { xy } => {
                write!(f, "the pixel position ({}, {}) is not finite", xy[0], xy[1])
            }
            Self::TooManyKeypoints => write!(f, "more than 2^32 - 1 keypoints in one image"),
            Self::LengthMismatch {
                what,
                expected,
                got,
            } => write!(f, "{got} {what} for {expected} matches"),
            Self::CameraParams {
                model,
                expected,
                got,
            } => write!(
                f,
                "the {model} camera model takes {expected} parameters, not {got}"
            ),
            Self::CameraSize { width, height } => {
                write!(f, "a {width}×{height} camera cannot be stored")
            }
            Self::UnknownId { what, id } => write!(f, "the database has no {what} with id {id}"),
            Self::DuplicateImage { name } => write!(f, "the image {name:?} was added twice"),
            Self::SelfPair { image } => write!(f, "the image {image:?} is paired with itself"),
            Self::KeypointIndex {
                pair,
                image,
                index,
                count,
            } => write!(
                f,
                "pair {pair}: keypoint {index} of {image:?} does not exist (it has {count})"
            ),
            Self::InvalidValue { owner, problem } => write!(f, "{owner}: {problem}"),
            Self::AlreadyExists { path } => write!(
                f,
                "{} already exists (remove it, or open it to resume)",
                path.display()
            ),
            Self::Malformed { path, problem } => write!(f, "{}: {problem}", path.display()),
            Self::Sqlite {
                path,
                action,
                source,
            } => write!(f, "{}: {action}: {source}", path.display()),
            #[cfg(feature = "hloc")]
            Self::Hdf5 {
                path,
                action,
                source,
            } => write!(f, "{}: {action}: {source}", path.display()),
        }
    }
}

impl std::error::Error for SfmError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Sqlite { source, .. } => Some(source),
            #[cfg(feature = "hloc")]
            Self::Hdf5 { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// `name0 ↔ name1`, the way errors name a pair.
pub(crate) fn pair_label(name0: &str, name1: &str) -> String {
    format!("{name0} ↔ {name1}")
}
