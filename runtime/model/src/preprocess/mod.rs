//! Pre-processing exactly as the official inference code (spec §8): images, queries and
//! point-cloud files; and every file format of numbers, read and written here only (NPY,
//! query and correspondence tables, CSV).

mod antialias;
mod cloud;
mod error;
mod image;
mod npy;
mod queries;
mod table;

pub use antialias::{prepare_2d3d_rgb8, resize_antialias_rgb8};
pub use cloud::{
    CLOUD_EXTENSIONS, read_cloud_file, read_npy, read_pcd, read_ply, read_xyz, write_coloured_ply,
};
pub use error::PreprocessError;
pub use image::{
    IMAGENET_MEAN, IMAGENET_STD, MAX_IMAGE_PIXELS, PlanarImage, RgbImage, decode_image,
    normalize_imagenet, normalize_imagenet_rgb8, normalize_resize_rgb8, resize_bilinear, write_png,
};
pub use npy::{NpyArray, NpyDtype, parse_npy, write_npy_f64};
pub use queries::{
    check_queries, downscale_int_queries, downscale_queries, upscale_int_queries,
    upscale_predictions,
};
pub use table::{CsvValue, QueryTable, parse_csv_rows, parse_query_table, write_csv};
