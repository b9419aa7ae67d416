//! The reference timing setup, as a library: the LARGE stage-2 model with random weights of
//! the official shapes, and inputs of the sizes `../shared/notes/performance.md` times.
//!
//! * two 512×384 images (deterministic noise in about `[-1, 1]`, as normalised pixels);
//! * two clouds of 20 000 points on a sphere of radius 0.59, on the 2 cm grid: about 9 800
//!   occupied voxels, like a scan;
//! * 5000 queries: cell centres of a pixel grid, or every fourth source point.
//!
//! `unicorrn bench` and `cargo bench -p unicorrn-model --bench large_directions` run on it,
//! so the numbers need no download.

use unicorrn_nn::RandomWeights;
use unicorrn_ptv3::PointBatch;
use unicorrn_tensor::Mat;
use unicorrn_vit::Image;

use crate::{Input, LoadOptions, ModelError, Preset, UniCorrn, large_stage2_shapes};

/// The GEMM counters a benchmark reads its FLOP rates from.
pub use unicorrn_tensor::counters;

/// Network image height of the timing inputs.
pub const IMAGE_HEIGHT: usize = 384;
/// Network image width of the timing inputs.
pub const IMAGE_WIDTH: usize = 512;
/// Points per timing cloud.
pub const CLOUD_POINTS: usize = 20_000;
/// Queries per timed forward.
pub const QUERIES: usize = 5000;

/// A direction of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Image to image.
    Img2Img,
    /// Image to point cloud.
    Img2Pcd,
    /// Point cloud to point cloud.
    Pcd2Pcd,
}

impl Direction {
    /// The three directions the reference timings cover, in their order.
    pub const ALL: [Self; 3] = [Self::Img2Img, Self::Img2Pcd, Self::Pcd2Pcd];

    /// `img2img`, `img2pcd` or `pcd2pcd`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Img2Img => "img2img",
            Self::Img2Pcd => "img2pcd",
            Self::Pcd2Pcd => "pcd2pcd",
        }
    }
}

/// The LARGE stage-2 model with random weights for every key of the official state dict
/// (uniform in `±1/√fan_in`, LayerNorm scales 1), and the weights it borrows.
///
/// # Errors
/// [`ModelError`] only if the shipped preset and shape list disagree (a build defect).
pub fn random_large_model(seed: u64) -> Result<UniCorrn, ModelError> {
    random_large_model_with(seed, &LoadOptions::default())
}

/// [`random_large_model`] with load options (bf16). The weights are made one tensor at a
/// time as the model asks for them ([`RandomWeights`], the same values for every
/// precision), so a bf16 build never holds the 2.4 GB of f32 weights at once.
///
/// # Errors
/// As [`random_large_model`]; [`ModelError::Bf16`] when the bf16 backend cannot run here.
pub fn random_large_model_with(seed: u64, options: &LoadOptions) -> Result<UniCorrn, ModelError> {
    let config = Preset::LargeStage2.config()?;
    let weights = RandomWeights::new(&large_stage2_shapes(), seed);
    UniCorrn::load_with(&config, &weights, options).map(|(model, _)| model)
}

/// The timing inputs, built once and borrowed by each direction.
pub struct BenchInputs {
    image_a: Image,
    image_b: Image,
    cloud_a: PointBatch,
    cloud_b: PointBatch,
    pixel_queries: Mat,
    point_queries: Mat,
}

impl BenchInputs {
    /// Builds the images, clouds and queries (deterministic).
    ///
    /// # Errors
    /// [`ModelError::Input`] only if the generators produced an invalid input (a defect).
    pub fn new() -> Result<Self, ModelError> {
        let bad = |problem: String| ModelError::Input {
            input: "bench inputs",
            problem,
        };
        let image = |seed| noise_image(IMAGE_HEIGHT, IMAGE_WIDTH, seed).map_err(bad);
        let (image_a, image_b) = (image(1)?, image(2)?);
        let (cloud_a, cloud_b) = (
            PointBatch::sphere(CLOUD_POINTS, 1).map_err(|e| bad(e.to_string()))?,
            PointBatch::sphere(CLOUD_POINTS, 2).map_err(|e| bad(e.to_string()))?,
        );
        let pixel_queries = pixel_grid(IMAGE_WIDTH, IMAGE_HEIGHT, QUERIES).map_err(bad)?;
        let point_queries = every_nth_point(&cloud_a, QUERIES).map_err(bad)?;
        Ok(Self {
            image_a,
            image_b,
            cloud_a,
            cloud_b,
            pixel_queries,
            point_queries,
        })
    }

    /// Source, target and queries of `direction`.
    pub fn direction(&self, direction: Direction) -> (Input<'_>, Input<'_>, &Mat) {
        match direction {
            Direction::Img2Img => (
                Input::Image(&self.image_a),
                Input::Image(&self.image_b),
                &self.pixel_queries,
            ),
            Direction::Img2Pcd => (
                Input::Image(&self.image_a),
                Input::Cloud(&self.cloud_b),
                &self.pixel_queries,
            ),
            Direction::Pcd2Pcd => (
                Input::Cloud(&self.cloud_a),
                Input::Cloud(&self.cloud_b),
                &self.point_queries,
            ),
        }
    }

    /// Occupied 2 cm voxels of the two clouds.
    pub fn cloud_voxels(&self) -> [usize; 2] {
        [&self.cloud_a, &self.cloud_b].map(|c| {
            let mut cells: Vec<[i32; 3]> = c.grid().to_vec();
            cells.sort_unstable();
            cells.dedup();
            cells.len()
        })
    }
}

/// A deterministic pseudo-random image in about `[-1, 1]`.
fn noise_image(h: usize, w: usize, seed: u32) -> Result<Image, String> {
    let data = (0..3 * h * w)
        .map(|i| {
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 16) as f32 / 32768.0 - 1.0
        })
        .collect();
    Image::new(data, h, w).map_err(|e| e.to_string())
}

/// `n` pixel queries on a regular grid over a `w × h` image (cell centres).
fn pixel_grid(w: usize, h: usize, n: usize) -> Result<Mat, String> {
    let cols = ((n as f64 * w as f64 / h as f64).sqrt().ceil() as usize).max(1);
    let rows = n.div_ceil(cols);
    let data = (0..n)
        .flat_map(|i| {
            let (r, c) = (i / cols, i % cols);
            [
                (c as f32 + 0.5) * w as f32 / cols as f32,
                (r as f32 + 0.5) * h as f32 / rows as f32,
            ]
        })
        .collect();
    Mat::from_vec(data, n, 2).map_err(|e| e.to_string())
}

/// `n` point queries: every `len / n`-th source point.
fn every_nth_point(cloud: &PointBatch, n: usize) -> Result<Mat, String> {
    let step = (cloud.len() / n).max(1);
    let data: Vec<f32> = cloud
        .coord()
        .iter()
        .step_by(step)
        .take(n)
        .flatten()
        .copied()
        .collect();
    let rows = data.len() / 3;
    Mat::from_vec(data, rows, 3).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_have_the_reference_sizes() {
        let inputs = BenchInputs::new().unwrap();
        for d in Direction::ALL {
            let (src, _, queries) = inputs.direction(d);
            assert_eq!(queries.rows(), QUERIES, "{}", d.name());
            assert_eq!(queries.cols(), if d == Direction::Pcd2Pcd { 3 } else { 2 });
            assert_eq!(src.kind(), &d.name()[..3]);
        }
        // About 9 800 occupied voxels, as the reference's clouds.
        for v in inputs.cloud_voxels() {
            assert!((9000..10_600).contains(&v), "{v} voxels");
        }
    }
}
