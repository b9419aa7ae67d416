//! `unicorrn parity DIR`: runs every direction file of a fixture directory made with the
//! official PyTorch code in reference mode (the recorded serialization permutations, the
//! matrix-product kNN distances, the position stream pooled as its own value stream) and
//! compares every tensor both sides record.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use unicorrn_decoder::matching::{Distance, PositionStream, denormalize_points};
use unicorrn_model::{ForwardOptions, Input, ModelConfig, SafetensorsFile, UniCorrn};
use unicorrn_nn::Probe;
use unicorrn_ptv3::{IDENTITY, OrderSchedule, PointBatch};
use unicorrn_tensor::{Mat, MatRef};
use unicorrn_vit::Image;

use crate::CliError;
use crate::progress::{Verbosity, step};

/// Largest error allowed, relative to the tensor's scale `max(1, max |reference|)`.
pub const TOLERANCE: f32 = 1e-4;

/// One compared tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// `file/tensor`.
    pub name: String,
    /// Largest absolute difference.
    pub max_abs: f32,
    /// `max_abs` over the scale.
    pub max_rel: f32,
    /// Within [`TOLERANCE`] (and no NaN, same element count).
    pub pass: bool,
}

#[derive(Default)]
struct Recorder(BTreeMap<String, Vec<f32>>);

impl Probe for Recorder {
    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        self.0.insert(name.to_owned(), tensor.to_mat().into_vec());
    }
}

fn f32s(file: &SafetensorsFile, key: &str) -> Option<(Vec<usize>, Vec<f32>)> {
    let raw = file.raw(key)?;
    (raw.dtype == "F32").then(|| {
        let data = raw
            .bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        (raw.shape.to_vec(), data)
    })
}

fn ints(file: &SafetensorsFile, key: &str) -> Option<Vec<i64>> {
    let raw = file.raw(key)?;
    match raw.dtype {
        "I64" => Some(
            raw.bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
        ),
        "I32" => Some(
            raw.bytes
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
        ),
        _ => None,
    }
}

fn missing(file: &str, key: &str) -> CliError {
    CliError::new(format!("{file}: the fixture has no usable `{key}`"))
}

enum Side {
    Image(Image),
    Cloud(PointBatch),
}

impl Side {
    fn of(fx: &SafetensorsFile, name: &str, side: &str) -> Result<Self, CliError> {
        let img = format!("input.{side}_img");
        if let Some((shape, data)) = f32s(fx, &img) {
            let (h, w) = match shape.as_slice() {
                &[1, 3, h, w] => (h, w),
                other => {
                    return Err(CliError::new(format!(
                        "{name}: `{img}` has shape {other:?}"
                    )));
                }
            };
            return Image::new(data, h, w)
                .map(Self::Image)
                .map_err(|e| CliError::new(format!("{name}: `{img}`: {e}")));
        }
        let pk = format!("input.{side}_points");
        let (_, points) = f32s(fx, &pk).ok_or_else(|| missing(name, &pk))?;
        let gk = format!("input.{side}_grid_coord");
        let grid = ints(fx, &gk).ok_or_else(|| missing(name, &gk))?;
        let lk = format!("input.{side}_lengths");
        let lengths = ints(fx, &lk).ok_or_else(|| missing(name, &lk))?;
        let coord = points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let grid = grid
            .chunks_exact(3)
            .map(|c| c.iter().map(|&v| i32::try_from(v).unwrap_or(i32::MAX)))
            .map(|mut it| [0; 3].map(|_: i32| it.next().unwrap_or(0)))
            .collect();
        let mut end = 0usize;
        let offsets = lengths
            .iter()
            .map(|&n| {
                end += usize::try_from(n).unwrap_or(0);
                end
            })
            .collect();
        PointBatch::from_points(coord, grid, offsets)
            .map(Self::Cloud)
            .map_err(|e| CliError::new(format!("{name}: the {side} cloud: {e}")))
    }

    fn input(&self) -> Input<'_> {
        match self {
            Self::Image(i) => Input::Image(i),
            Self::Cloud(c) => Input::Cloud(c),
        }
    }
}

/// The fixture's recorded `randperm` of every stage (identity where none was drawn).
fn schedule(fx: &SafetensorsFile, prefix: &str, stages: usize) -> OrderSchedule {
    OrderSchedule::Explicit(
        (0..stages)
            .map(
                |s| match ints(fx, &format!("{prefix}.stage{s}.randperm")).as_deref() {
                    Some(&[a, b, c, d]) => [a, b, c, d].map(|v| usize::try_from(v).unwrap_or(0)),
                    _ => IDENTITY,
                },
            )
            .collect(),
    )
}

fn compare(name: String, ours: &[f32], reference: &[f32]) -> Row {
    if ours.len() != reference.len() {
        return Row {
            name,
            max_abs: f32::INFINITY,
            max_rel: f32::INFINITY,
            pass: false,
        };
    }
    let scale = reference.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let mut max_abs = 0.0f32;
    let mut nan = false;
    for (a, b) in ours.iter().zip(reference) {
        let d = (a - b).abs();
        nan |= d.is_nan();
        max_abs = max_abs.max(d);
    }
    let max_rel = max_abs / scale;
    Row {
        name,
        max_abs,
        max_rel,
        pass: !nan && max_rel <= TOLERANCE,
    }
}

/// Compares one direction file.
fn check(
    model: &UniCorrn,
    stages: usize,
    name: &str,
    fx: &SafetensorsFile,
) -> Result<Vec<Row>, CliError> {
    let (src, tgt) = (Side::of(fx, name, "src")?, Side::of(fx, name, "tgt")?);
    let (qshape, qdata) =
        f32s(fx, "input.query_pos").ok_or_else(|| missing(name, "input.query_pos"))?;
    let cols = qshape.last().copied().unwrap_or(0);
    let queries = Mat::from_vec(qdata, qshape.iter().product::<usize>() / cols.max(1), cols)
        .map_err(|e| CliError::new(format!("{name}: input.query_pos: {e}")))?;
    let options = ForwardOptions {
        src_schedule: schedule(fx, "pcd_src", stages),
        tgt_schedule: schedule(fx, "pcd_tgt", stages),
        knn_distance: Distance::MatrixProduct,
        position_stream: PositionStream::Values,
        ..ForwardOptions::default()
    };
    let mut rec = Recorder::default();
    let out = model
        .forward(
            src.input(),
            tgt.input(),
            queries.as_ref(),
            &options,
            &mut rec,
        )
        .map_err(|e| CliError::new(format!("{name}: {e}")))?;
    if let Side::Image(img) = &tgt {
        let px = unicorrn_decoder::matching::corr_to_pixels(&out.corr, img.width(), img.height());
        rec.0.insert("derived.corr_px".into(), px.into_vec());
    } else if let (Some((_, c)), Some((_, l))) = (
        f32s(fx, "input.tgt_norm_centroid"),
        f32s(fx, "input.tgt_norm_length"),
    ) && c.len() == 3
        && l.len() == 1
    {
        let d = denormalize_points(&out.corr, [c[0], c[1], c[2]], l[0]);
        rec.0.insert("derived.corr_denorm".into(), d.into_vec());
    }
    rec.0.insert("derived.confidence".into(), out.info.clone());
    let mut rows = Vec::new();
    for (key, ours) in &rec.0 {
        if let Some((_, reference)) = f32s(fx, key) {
            rows.push(compare(format!("{name}/{key}"), ours, &reference));
        }
    }
    Ok(rows)
}

/// Renders the table.
pub fn render(rows: &[Row]) -> String {
    let width = rows.iter().map(|r| r.name.len()).max().unwrap_or(6).max(6);
    let mut s = format!(
        "{:width$}  {:>12}  {:>12}  pass\n",
        "tensor", "max abs err", "max rel err"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:width$}  {:>12.3e}  {:>12.3e}  {}",
            r.name,
            r.max_abs,
            r.max_rel,
            if r.pass { "yes" } else { "NO" }
        );
    }
    s
}

/// Every direction file of `dir` against the model built from the config each names.
///
/// # Errors
/// [`CliError`] for an unreadable directory, config or weights, or a file that cannot run.
pub fn check_dir(dir: &Path, verbosity: Verbosity) -> Result<Vec<Row>, CliError> {
    let weights_path = dir.join("weights.safetensors");
    let weights = SafetensorsFile::open(&weights_path)
        .map_err(|e| CliError::new(format!("{}: {e}", weights_path.display())))?;
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| CliError::new(format!("cannot read {}: {e}", dir.display())))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors") && *p != weights_path)
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(CliError::new(format!(
            "{}: no fixture files (*.safetensors)",
            dir.display()
        )));
    }
    let mut models: BTreeMap<String, (UniCorrn, usize)> = BTreeMap::new();
    let mut rows = Vec::new();
    for path in files {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let fx = SafetensorsFile::open(&path)
            .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
        let config_name = fx
            .metadata()
            .get("config")
            .cloned()
            .unwrap_or_else(|| "config.json".into());
        if !models.contains_key(&config_name) {
            let cpath = dir.join(&config_name);
            let text = unicorrn_model::read_text_bounded(
                &cpath,
                "config",
                unicorrn_model::MAX_CONFIG_FILE_BYTES,
            )
            .map_err(|e| CliError::new(e.to_string()))?;
            let config = ModelConfig::from_json(&text)
                .map_err(|e| CliError::new(format!("{}: {e}", cpath.display())))?;
            let stages = config
                .ptv3()
                .map_err(|e| CliError::new(format!("{}: {e}", cpath.display())))?
                .stages();
            let (model, _) = UniCorrn::load(&config, &weights)
                .map_err(|e| CliError::new(format!("{}: {e}", cpath.display())))?;
            models.insert(config_name.clone(), (model, stages));
        }
        let (model, stages) = &models[&config_name];
        let (r, _) = step(name.clone(), verbosity, || {
            check(model, *stages, &name, &fx)
        });
        rows.extend(r?);
    }
    Ok(rows)
}

/// `unicorrn parity DIR`: prints the table; exit code 1 when any tensor is out of
/// tolerance.
///
/// # Errors
/// As [`check_dir`], and a failure listing the tensors out of tolerance.
pub fn run(dir: &Path, verbosity: Verbosity) -> Result<(), CliError> {
    let rows = check_dir(dir, verbosity)?;
    print!("{}", render(&rows));
    let failed: Vec<&str> = rows
        .iter()
        .filter(|r| !r.pass)
        .map(|r| r.name.as_str())
        .collect();
    println!(
        "{} tensors compared, {} outside {TOLERANCE:e}",
        rows.len(),
        failed.len()
    );
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::new(format!(
            "parity failed for {}",
            failed.join(", ")
        )))
    }
}
