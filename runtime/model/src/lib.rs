//! The full UniCorrn model, assembled from a config and a checkpoint.
//!
//! * [`SafetensorsFile`]: a memory-mapped `.safetensors` checkpoint. Aligned f32 tensors are
//!   borrowed straight from the map; misaligned ones are copied and f16/bf16 converted, and
//!   the load report says which.
//! * [`ModelConfig`]: the official `config.json` as typed sections with the official field
//!   names (a field that is not an official one is an error naming it); [`Preset`]: the shipped
//!   LARGE stage-2 and tiny configs; [`large_stage2_shapes`]: the LARGE state dict's keys and
//!   shapes, for random weights (benchmarks without the download).
//! * [`UniCorrn`]: every module built from the config and the weights (a clean load of every
//!   key), in f32 or, through [`UniCorrn::load_with`] and [`LoadOptions`], with bf16 Linear
//!   layers ([`Precision`]); `forward` matches queries of one side ([`Input`]: an image or
//!   a cloud) into the other for all four directions, returning [`Correspondences`] (corr
//!   and raw confidence) and, through a probe and [`Trace`], every intermediate the
//!   fixtures record. `encode` once and `correspond` many times ([`Encoding`]);
//!   `forward_batch` takes `B` pairs ([`BatchPair`]), the official batch dimension, each
//!   answered as its own `forward`.
//!   [`ForwardOptions`]: threads, query chunk, serialization schedules, kNN distance form.
//!   [`ModelError`] names what was refused.
//! * [`cache`]: where the downloaded weights live ([`cache::default_cache_dir`],
//!   [`cache::cached_weights`]) and what to say when there are none.
//! * [`bench`](mod@bench): the reference timing setup (the LARGE model with random weights, inputs of
//!   the reference sizes), for `unicorrn bench`. `forward_timed` also returns [`StageTimes`].
//! * One loader of files: [`read_config`] (the official JSON or YAML, [`yaml`]) and
//!   [`load_checkpoint`] (safetensors or the official `.pth`) into a [`Loaded`] model with its
//!   load report; [`LoadFileError`] names the file.
//! * [`parity`](mod@parity): the parity harness (fixture files made with the official code,
//!   reference mode, one tolerance), for `unicorrn parity` and the workspace's tests.
//! * [`PthCheckpoint`]: the official PyTorch `.pth` read directly (zip + pickle subset,
//!   nothing executed), `ckpt["model"]` only, `module.` stripped; [`convert_pth_to_safetensors`]
//!   writes it as safetensors ([`ConvertReport`]); [`PthError`] names what was malformed;
//!   [`crc32`] is the zip checksum it verifies.
//! * Pre-processing as the official inference code (spec §8): [`decode_image`] (PNG/JPEG),
//!   [`normalize_imagenet`], [`resize_bilinear`] (torch's bilinear, no antialias; the 2D-2D
//!   path), [`resize_antialias_rgb8`] and [`prepare_2d3d_rgb8`] (torchvision v2's antialiased
//!   uint8 resize, then the normalisation: the 2D-3D datasets' path), query
//!   scaling with the reference's truncation ([`downscale_int_queries`], …); point clouds
//!   from [`read_ply`] (ASCII, binary LE or BE), [`read_npy`], [`read_xyz`];
//!   [`PreprocessError`] names what was refused.
//! * Tables of numbers, read and written in one place: [`parse_npy`] and [`write_npy_f64`],
//!   query files ([`parse_query_table`]), correspondence CSVs ([`parse_csv_rows`]) and
//!   [`write_csv`].
#![deny(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate: files, maps and threads are what it is for"
)]

pub mod bench;
pub mod cache;
mod config;
mod error;
mod files;
mod io;
mod load;
mod mapped;
mod model;
pub mod parity;
mod preprocess;
mod presets;
mod pth;
mod safetensors_file;
mod timing;
mod workspace;
pub mod yaml;

pub use config::{
    Backbone, ConfigError, Decoder, FeatEncoder, ImageEncoder, ImageUpsampler, ModelConfig,
    PointEncoder, PointUpsampler, bounds as config_bounds,
};
pub use error::{ModelError, ModuleError};
pub use files::{
    FileError, FileProblem, MAX_CLOUD_FILE_BYTES, MAX_CONFIG_FILE_BYTES, MAX_IMAGE_FILE_BYTES,
    MAX_TABLE_FILE_BYTES, SNIFF_BYTES, read_file_bounded, read_file_sniffed, read_text_bounded,
};
pub use io::{
    CloudInput, Correspondences, ForwardOptions, ImageInput, Input, LoadOptions, SideTrace, Trace,
};
pub use load::{
    LoadFileError, Loaded, load_checkpoint, open_checkpoint, parameter_count, read_config,
};
pub use model::{BatchPair, Encoding, UniCorrn};
pub use preprocess::{
    CLOUD_EXTENSIONS, CsvValue, NpyArray, NpyDtype, QueryTable, parse_csv_rows, parse_npy,
    parse_query_table, read_cloud_file, read_pcd, write_coloured_ply, write_csv, write_npy_f64,
    write_png,
};
pub use preprocess::{
    IMAGENET_MEAN, IMAGENET_STD, MAX_IMAGE_PIXELS, PlanarImage, PreprocessError, RgbImage,
    check_queries, decode_image, downscale_int_queries, downscale_queries, normalize_imagenet,
    normalize_imagenet_rgb8, normalize_resize_rgb8, prepare_2d3d_rgb8, read_npy, read_ply,
    read_xyz, resize_antialias_rgb8, resize_bilinear, upscale_int_queries, upscale_predictions,
};
pub use presets::{Preset, large_stage2_shapes};
pub use pth::{
    ConvertReport, PthCheckpoint, PthError, convert_pth_to_safetensors,
    convert_pth_to_safetensors_with, crc32,
};
pub use safetensors_file::{CheckpointError, RawTensor, SafetensorsFile};
pub use timing::{STAGE_NAMES, Stage, StageTimes};
/// The arithmetic of the dense layers and the bf16 kernel's backend, chosen at load.
pub use unicorrn_nn::{Bf16Backend, Precision};
// The types of the forward options' fields, of the load report and of a weight source:
// the model's users need no dependency on the crates that define them.
pub use unicorrn_decoder::matching::{Distance, PositionStream};
pub use unicorrn_nn::{DType, LoadReport, NoProbe, Probe, WeightSource};
pub use unicorrn_ptv3::OrderSchedule;
pub use unicorrn_tensor::Par;
pub use workspace::Workspace;

/// Normalised image predictions `(x/W, y/H)` to network pixels: the decoder's one
/// conversion, which the pipelines use too.
pub use unicorrn_decoder::matching::corr_to_pixels;
