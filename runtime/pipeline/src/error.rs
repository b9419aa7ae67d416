//! What a pipeline refuses, by stage.

use std::fmt;

use unicorrn_geometry::GeometryError;
use unicorrn_model::{ModelError, PreprocessError};

use crate::fine::FineError;
use crate::request::Which;

/// A pipeline stage refused its input.
#[derive(Clone, Debug, PartialEq)]
pub enum PipelineError {
    /// Decoding or pre-processing an image, a cloud or the queries.
    Preprocess(PreprocessError),
    /// The model refused its inputs.
    Model(ModelError),
    /// A cloud could not be normalised or gridded, or a pose could not be estimated.
    Geometry {
        /// What was being done (`"normalising the source cloud"`, `"rigid RANSAC"`, …).
        stage: &'static str,
        /// The geometry error.
        error: GeometryError,
    },
    /// The coarse-to-fine stage refused its inputs.
    Fine(FineError),
    /// A stage produced a NaN or an infinity: refused here rather than written out as
    /// `null` or `NaN` by the commands.
    NonFinite {
        /// The stage that produced it (`"the model (source → target)"`, …).
        stage: &'static str,
        /// Which value (`"match"`, `"confidence"`, `"returned match"`, …).
        what: &'static str,
        /// Its row (the query's position).
        index: usize,
    },
    /// One side of a request could not be prepared for the model (a [`crate::run`]
    /// request; the inner error names the image or cloud: "source cloud: point 3 …").
    Side {
        /// Which side.
        side: Which,
        /// Why.
        error: Box<PipelineError>,
    },
    /// An image could not be prepared for the model.
    Image(Box<PipelineError>),
    /// An input no stage can take (named, with the reason).
    Input {
        /// Which input.
        input: InputName,
        /// What is wrong with it.
        problem: String,
    },
}

/// Which input a stage refused ([`PipelineError::Input`]): the commands pick their message
/// (the query file, the cloud file) by this, not by the text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum InputName {
    /// The query pixels or points.
    Queries,
    /// The pixel grid that lays the queries (its step, the image it covers).
    Grid,
    /// The matching mode, for a direction that does not take it.
    Mode,
    /// A match set given to a pose solver.
    Matches,
    /// A crop of the coarse-to-fine stage.
    Crop,
    /// An image.
    Image,
    /// A point cloud whose side is named around the error ([`PipelineError::Side`]).
    Cloud,
    /// The source point cloud.
    SourceCloud,
    /// The target point cloud.
    TargetCloud,
}

impl fmt::Display for InputName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Queries => "queries",
            Self::Grid => "grid",
            Self::Mode => "mode",
            Self::Matches => "matches",
            Self::Crop => "crop",
            Self::Image => "image",
            Self::Cloud => "cloud",
            Self::SourceCloud => "source cloud",
            Self::TargetCloud => "target cloud",
        })
    }
}

impl PipelineError {
    pub(crate) fn input(input: InputName, problem: impl Into<String>) -> Self {
        Self::Input {
            input,
            problem: problem.into(),
        }
    }

    pub(crate) fn geometry(stage: &'static str) -> impl FnOnce(GeometryError) -> Self {
        move |error| Self::Geometry { stage, error }
    }
}

impl fmt::Display for PipelineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Preprocess(e) => e.fmt(f),
            Self::Model(e) => e.fmt(f),
            Self::Geometry { stage, error } => write!(f, "{stage}: {error}"),
            Self::Fine(e) => write!(f, "coarse-to-fine: {e}"),
            Self::NonFinite { stage, what, index } => {
                write!(f, "{stage}: {what} {index} is NaN or infinite")
            }
            Self::Side { side, error } => write!(f, "{side} {error}"),
            Self::Image(error) => write!(f, "image: {error}"),
            Self::Input { input, problem } => write!(f, "{input}: {problem}"),
        }
    }
}

impl PipelineError {
    /// Whether the queries were refused (outside the image, not finite, none at all): the
    /// commands then name the query file.
    pub fn is_about_queries(&self) -> bool {
        match self {
            Self::Preprocess(PreprocessError::QueryOutsideImage { .. }) => true,
            Self::Input { input, .. } => *input == InputName::Queries,
            _ => false,
        }
    }
}

impl std::error::Error for PipelineError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Preprocess(e) => Some(e),
            Self::Model(e) => Some(e),
            Self::Geometry { error, .. } => Some(error),
            Self::Fine(e) => Some(e),
            Self::Side { error, .. } | Self::Image(error) => Some(error.as_ref()),
            Self::NonFinite { .. } | Self::Input { .. } => None,
        }
    }
}

impl From<PreprocessError> for PipelineError {
    fn from(e: PreprocessError) -> Self {
        Self::Preprocess(e)
    }
}

impl From<ModelError> for PipelineError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

impl From<FineError> for PipelineError {
    fn from(e: FineError) -> Self {
        Self::Fine(e)
    }
}
