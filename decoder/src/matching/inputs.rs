//! What the decoder is given (spec §5): the query side's features, the memory side's
//! features and positions, in the layouts the upsamplers produce.

use unicorrn_tensor::MatRef;

/// Image or point cloud: fixes the descriptor projection, the position embedding, the RoPE
/// and the coordinate width of a side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Modality {
    /// Positions `(x, y)`.
    Image,
    /// Positions `(x, y, z)`.
    Points,
}

impl Modality {
    /// Coordinate width: 2 or 3.
    pub fn coord_dim(self) -> usize {
        match self {
            Self::Image => 2,
            Self::Points => 3,
        }
    }
}

/// The query (source) side.
#[derive(Clone, Copy, Debug)]
pub enum Source<'a> {
    /// The upsampled token grid `(height·width, DEC_EMBED_DIM)`, row-major, `height × width`
    /// = `H/4 × W/4`; queries are pixels `(x, y)` of the `cell_size·width × cell_size·height`
    /// network image.
    Image {
        /// `(height·width, C)` features.
        feat: MatRef<'a>,
        /// Grid rows (`H/4`).
        height: usize,
        /// Grid columns (`W/4`).
        width: usize,
    },
    /// One level-1 cloud: `feat (N, C)` and `coord (N, 3)`; queries are 3D points in the
    /// cloud's normalised frame.
    Points {
        /// `(N, C)` features.
        feat: MatRef<'a>,
        /// `(N, 3)` coordinates.
        coord: MatRef<'a>,
    },
}

impl<'a> Source<'a> {
    /// The side's modality.
    pub fn modality(&self) -> Modality {
        match self {
            Self::Image { .. } => Modality::Image,
            Self::Points { .. } => Modality::Points,
        }
    }

    pub(crate) fn feat(&self) -> MatRef<'a> {
        match self {
            Self::Image { feat, .. } | Self::Points { feat, .. } => *feat,
        }
    }
}

/// The memory (target) side.
#[derive(Clone, Copy, Debug)]
pub enum Memory<'a> {
    /// The upsampled token grid `(height·width, C)` and its cell centres `coord (height·width,
    /// 2)` = `coord_map4`, `(x, y)` normalised by the grid extent.
    Image {
        /// `(height·width, C)` features.
        feat: MatRef<'a>,
        /// `(height·width, 2)` normalised cell centres.
        coord: MatRef<'a>,
        /// Grid rows (`H/4`).
        height: usize,
        /// Grid columns (`W/4`).
        width: usize,
    },
    /// One level-1 cloud: `feat (N, C)`, `coord (N, 3)`.
    Points {
        /// `(N, C)` features.
        feat: MatRef<'a>,
        /// `(N, 3)` coordinates.
        coord: MatRef<'a>,
    },
}

impl<'a> Memory<'a> {
    /// The side's modality.
    pub fn modality(&self) -> Modality {
        self.as_source().modality()
    }

    pub(crate) fn feat(&self) -> MatRef<'a> {
        self.as_source().feat()
    }

    /// The same grid or cloud as a query side holds it: a memory side is a source side
    /// plus, for an image, its cell centres.
    fn as_source(&self) -> Source<'a> {
        match *self {
            Self::Image {
                feat,
                height,
                width,
                ..
            } => Source::Image {
                feat,
                height,
                width,
            },
            Self::Points { feat, coord } => Source::Points { feat, coord },
        }
    }

    pub(crate) fn coord(&self) -> MatRef<'a> {
        match self {
            Self::Image { coord, .. } | Self::Points { coord, .. } => *coord,
        }
    }
}

/// Everything one decoder call matches: the query side, the memory side and the queries,
/// which are positions on the query side.
#[derive(Clone, Copy, Debug)]
pub struct DecoderInputs<'a> {
    /// The query (source) side.
    pub source: Source<'a>,
    /// The memory (target) side.
    pub memory: Memory<'a>,
    /// `(Q, 2)` pixels `(x, y)` of the network image for an image source, `(Q, 3)` points
    /// in the source cloud's frame for a point source.
    pub queries: MatRef<'a>,
}
