//! What pre-processing refuses, by name.

use std::fmt;
use std::path::PathBuf;
use std::string::String;

/// A pre-processing input that was refused.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum PreprocessError {
    /// The bytes are not a PNG or JPEG image the decoder can read.
    ImageDecode {
        /// The decoder's reason.
        reason: String,
    },
    /// An image with zero width or height.
    EmptyImage,
    /// An image whose header claims more pixels than the decoder accepts.
    ImageTooLarge {
        /// Width from the header.
        width: usize,
        /// Height from the header.
        height: usize,
        /// The limit in pixels ([`MAX_IMAGE_PIXELS`](crate::MAX_IMAGE_PIXELS)).
        limit: u64,
    },
    /// A buffer whose length is not what its stated shape needs.
    Shape {
        /// Which buffer.
        what: &'static str,
        /// Elements expected from the shape (`None` when the shape overflows).
        expected: Option<usize>,
        /// Elements given.
        actual: usize,
    },
    /// A point-cloud file that could not be read.
    Cloud {
        /// `"ply"`, `"pcd"`, `"npy"` or `"xyz"`.
        format: &'static str,
        /// What was wrong.
        problem: String,
    },
    /// A table of numbers (a query file, a correspondence CSV) that could not be read.
    Table {
        /// What was wrong, with the line.
        problem: String,
    },
    /// A cloud file whose extension names no reader.
    CloudExtension {
        /// The file.
        path: PathBuf,
        /// The extensions that are read, e.g. `".ply, .pcd, .npy, .xyz, .txt"`.
        supported: &'static str,
    },
    /// A file that could not be read.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// A query pixel outside `0 ≤ x < width`, `0 ≤ y < height` of its image.
    QueryOutsideImage {
        /// Index of the query.
        index: usize,
        /// Its x.
        x: f64,
        /// Its y.
        y: f64,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
}

impl fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ImageDecode { reason } => write!(f, "cannot decode the image: {reason}"),
            Self::EmptyImage => write!(f, "the image has no pixels"),
            Self::ImageTooLarge {
                width,
                height,
                limit,
            } => write!(
                f,
                "the image is {width}×{height} = {} pixels, more than the limit of {limit} \
                 pixels (MAX_IMAGE_PIXELS); shrink it first",
                (*width as u64) * (*height as u64)
            ),
            Self::Shape {
                what,
                expected: Some(e),
                actual,
            } => write!(f, "{what}: {actual} elements where its shape needs {e}"),
            Self::Shape { what, actual, .. } => {
                write!(f, "{what}: shape overflows ({actual} elements given)")
            }
            Self::Cloud { format, problem } => write!(f, "{format}: {problem}"),
            Self::Table { problem } => f.write_str(problem),
            Self::CloudExtension { path, supported } => write!(
                f,
                "{}: unknown point-cloud extension (read: {supported})",
                path.display()
            ),
            Self::Io { path, reason } => write!(f, "cannot read {}: {reason}", path.display()),
            Self::QueryOutsideImage {
                index,
                x,
                y,
                width,
                height,
            } => write!(
                f,
                "query {index} at ({x}, {y}) lies outside the {width}×{height} image"
            ),
        }
    }
}

impl core::error::Error for PreprocessError {}
