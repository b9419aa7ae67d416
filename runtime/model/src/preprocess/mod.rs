//! Pre-processing exactly as the official inference code (spec §8): images, queries and
//! point-cloud files.

mod cloud;
mod error;
mod image;
mod queries;

pub use cloud::{CLOUD_EXTENSIONS, read_cloud_file, read_npy, read_pcd, read_ply, read_xyz};
pub use error::PreprocessError;
pub use image::{
    IMAGENET_MEAN, IMAGENET_STD, PlanarImage, RgbImage, decode_image, normalize_imagenet,
    normalize_imagenet_rgb8, resize_bilinear,
};
pub use queries::{check_queries, downscale_int_queries, upscale_int_queries, upscale_predictions};
