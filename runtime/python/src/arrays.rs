//! numpy arrays in and out: every input checked here (dtype, shape, NaN, emptiness) with a
//! message naming the argument, before the pipeline sees it.

use numpy::ndarray::Array2;
use numpy::{
    Element, PyArray1, PyArray2, PyArray3, PyArrayMethods as _, PyUntypedArray,
    PyUntypedArrayMethods as _,
};
use pyo3::prelude::*;
use unicorrn_geometry::Intrinsics;
use unicorrn_pipeline::Queries2d;

use crate::errors::value_error;

/// What `obj` is, for messages: `an array of dtype float32 and shape (4, 2)` or `a list`.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    let text = |value: PyResult<Bound<'_, PyAny>>| {
        value
            .and_then(|v| v.str().map(|s| s.to_string()))
            .unwrap_or_else(|_| "?".to_owned())
    };
    if obj.cast::<PyUntypedArray>().is_ok() {
        format!(
            "an array of dtype {} and shape {}",
            text(obj.getattr("dtype")),
            text(obj.getattr("shape"))
        )
    } else {
        let name = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_owned(), |s| s.to_string());
        format!("a {name}")
    }
}

/// The channel order of an image array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Color {
    /// Red, green, blue (PIL, imageio, `unicorrn.read_image`).
    Rgb,
    /// Blue, green, red (OpenCV's `cv2.imread`).
    Bgr,
}

impl Color {
    /// `"rgb"` or `"bgr"`.
    pub(crate) fn parse(name: &str) -> PyResult<Self> {
        match name {
            "rgb" | "RGB" => Ok(Self::Rgb),
            "bgr" | "BGR" => Ok(Self::Bgr),
            other => Err(value_error(format!(
                "color must be \"rgb\" (PIL) or \"bgr\" (OpenCV), not {other:?}"
            ))),
        }
    }
}

/// An image as the pipeline takes it: RGB8, row-major.
pub(crate) struct Image {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) rgb: Vec<u8>,
}

/// `obj` as an `H×W×3 uint8` image in `color` order, copied to RGB.
pub(crate) fn image(name: &str, obj: &Bound<'_, PyAny>, color: Color) -> PyResult<Image> {
    let wrong = || {
        value_error(format!(
            "{name}: expected a numpy array of shape (H, W, 3) and dtype uint8, got {}",
            describe(obj)
        ))
    };
    let array = obj.cast::<PyArray3<u8>>().map_err(|_| wrong())?;
    let view = array
        .try_readonly()
        .map_err(|e| value_error(format!("{name}: cannot read the array: {e}")))?;
    let view = view.as_array();
    let (height, width, channels) = view.dim();
    if channels != 3 {
        return Err(wrong());
    }
    if width == 0 || height == 0 {
        return Err(value_error(format!(
            "{name}: the image is empty ({height}×{width} pixels)"
        )));
    }
    let mut rgb: Vec<u8> = view.iter().copied().collect();
    if color == Color::Bgr {
        rgb.chunks_exact_mut(3).for_each(|p| p.swap(0, 2));
    }
    Ok(Image { width, height, rgb })
}

/// The rows of a `(N, K)` array, in order (any strides).
fn rows<T: Element + Copy, const K: usize>(
    name: &str,
    array: &Bound<'_, PyArray2<T>>,
) -> PyResult<Vec<[T; K]>> {
    let view = array
        .try_readonly()
        .map_err(|e| value_error(format!("{name}: cannot read the array: {e}")))?;
    let view = view.as_array();
    Ok(view
        .rows()
        .into_iter()
        .map(|row| core::array::from_fn(|k| row[k]))
        .collect())
}

/// The first row with a NaN or an infinity, as a message.
fn check_finite<const K: usize>(name: &str, what: &str, rows: &[[f64; K]]) -> PyResult<()> {
    match rows.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
        None => Ok(()),
        Some(i) => Err(value_error(format!(
            "{name}: {what} {i} is NaN or infinite ({:?})",
            rows[i]
        ))),
    }
}

/// The number of columns of a 2-D array `obj`, if it is one.
fn columns(obj: &Bound<'_, PyAny>) -> Option<usize> {
    let array = obj.cast::<PyUntypedArray>().ok()?;
    match array.shape() {
        [_, k] => Some(*k),
        _ => None,
    }
}

fn widen<const K: usize>(rows: Vec<[f32; K]>) -> Vec<[f64; K]> {
    rows.into_iter().map(|r| r.map(f64::from)).collect()
}

/// `obj` as `(N, K)` float rows (float32 or float64, widened), checked finite and
/// non-empty; `what` names a row in messages (`"point"`, `"row"`).
pub(crate) fn float_rows<const K: usize>(
    name: &str,
    what: &str,
    obj: &Bound<'_, PyAny>,
) -> PyResult<Vec<[f64; K]>> {
    let rows = match (
        columns(obj),
        obj.cast::<PyArray2<f64>>(),
        obj.cast::<PyArray2<f32>>(),
    ) {
        (Some(k), Ok(a), _) if k == K => rows::<f64, K>(name, a)?,
        (Some(k), _, Ok(a)) if k == K => widen(rows::<f32, K>(name, a)?),
        _ => {
            return Err(value_error(format!(
                "{name}: expected a numpy array of shape (N, {K}) and dtype float32 or float64, \
                 got {}",
                describe(obj)
            )));
        }
    };
    if rows.is_empty() {
        return Err(value_error(format!(
            "{name}: the array is empty (0 {what}s)"
        )));
    }
    check_finite(name, what, &rows)?;
    Ok(rows)
}

/// A point cloud: float32 points stay float32 (prepared in f32 arithmetic, as the official
/// datasets' arrays are), float64 ones stay float64.
pub(crate) enum Cloud {
    /// float32 points.
    F32(Vec<[f32; 3]>),
    /// float64 points.
    F64(Vec<[f64; 3]>),
}

impl Cloud {
    /// The points in f64.
    pub(crate) fn to_f64(&self) -> Vec<[f64; 3]> {
        match self {
            Self::F32(p) => p.iter().map(|r| r.map(f64::from)).collect(),
            Self::F64(p) => p.clone(),
        }
    }
}

/// `obj` as an `(N, 3)` float32 or float64 cloud, checked finite and non-empty.
pub(crate) fn cloud(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Cloud> {
    let cloud = match (
        columns(obj),
        obj.cast::<PyArray2<f64>>(),
        obj.cast::<PyArray2<f32>>(),
    ) {
        (Some(3), Ok(a), _) => Cloud::F64(rows::<f64, 3>(name, a)?),
        (Some(3), _, Ok(a)) => Cloud::F32(rows::<f32, 3>(name, a)?),
        _ => {
            return Err(value_error(format!(
                "{name}: expected a numpy array of shape (N, 3) and dtype float32 or float64, \
                 got {}",
                describe(obj)
            )));
        }
    };
    let points = cloud.to_f64();
    if points.is_empty() {
        return Err(value_error(format!(
            "{name}: the cloud is empty (0 points)"
        )));
    }
    check_finite(name, "point", &points)?;
    Ok(cloud)
}

/// `obj` as `(N, 2)` pixel queries: float (sub-pixel) or int (the official int32 pixels).
pub(crate) fn pixel_queries(obj: &Bound<'_, PyAny>) -> PyResult<Queries2d> {
    let name = "queries";
    let integer = |rows: Vec<[i64; 2]>| -> PyResult<Queries2d> {
        let fit = |v: i64| {
            i32::try_from(v)
                .map_err(|_| value_error(format!("{name}: {v} does not fit a pixel index")))
        };
        let rows = rows
            .into_iter()
            .map(|[x, y]| Ok([fit(x)?, fit(y)?]))
            .collect::<PyResult<Vec<_>>>()?;
        Ok(Queries2d::Integer(rows))
    };
    let queries = if columns(obj) != Some(2) {
        None
    } else if let Ok(a) = obj.cast::<PyArray2<i32>>() {
        Some(Queries2d::Integer(rows::<i32, 2>(name, a)?))
    } else if let Ok(a) = obj.cast::<PyArray2<i64>>() {
        Some(integer(rows::<i64, 2>(name, a)?)?)
    } else if obj.cast::<PyArray2<f64>>().is_ok() || obj.cast::<PyArray2<f32>>().is_ok() {
        Some(Queries2d::Subpixel(float_rows::<2>(name, "row", obj)?))
    } else {
        None
    };
    let queries = queries.ok_or_else(|| {
        value_error(format!(
            "{name}: expected a numpy array of shape (N, 2), float (sub-pixel x, y) or int32 / \
             int64 (the official integer pixels), got {}",
            describe(obj)
        ))
    })?;
    if queries.is_empty() {
        return Err(value_error(format!("{name}: the array is empty (0 rows)")));
    }
    Ok(queries)
}

/// Camera intrinsics from `(fx, fy, cx, cy)` or a 3×3 matrix `K`.
pub(crate) fn intrinsics(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
    let invalid = |e: unicorrn_geometry::GeometryError| value_error(format!("{name}: {e}"));
    if let Ok(k) = obj.extract::<[[f64; 3]; 3]>() {
        return Intrinsics::from_matrix(&k).map_err(invalid);
    }
    if let Ok(k) = obj.cast::<PyArray2<f64>>()
        && columns(obj) == Some(3)
    {
        let rows = rows::<f64, 3>(name, k)?;
        if let [a, b, c] = rows[..] {
            return Intrinsics::from_matrix(&[a, b, c]).map_err(invalid);
        }
    }
    match obj.extract::<Vec<f64>>() {
        Ok(v) if v.len() == 4 => Intrinsics::new(v[0], v[1], v[2], v[3]).map_err(invalid),
        _ => Err(value_error(format!(
            "{name}: expected (fx, fy, cx, cy) or a 3×3 matrix K, got {}",
            describe(obj)
        ))),
    }
}

/// `(N, K)` rows as a numpy array.
pub(crate) fn table<'py, T: Element + Copy, const K: usize>(
    py: Python<'py>,
    rows: &[[T; K]],
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let flat: Vec<T> = rows.as_flattened().to_vec();
    let array = Array2::from_shape_vec((rows.len(), K), flat)
        .map_err(|e| crate::errors::runtime_error(format!("a result table: {e}")))?;
    Ok(PyArray2::from_owned_array(py, array))
}

/// Indices as an int64 numpy array.
pub(crate) fn indices<'py>(
    py: Python<'py>,
    index: &[usize],
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let values = index
        .iter()
        .map(|&i| i64::try_from(i))
        .collect::<Result<Vec<i64>, _>>()
        .map_err(|e| crate::errors::runtime_error(format!("an index: {e}")))?;
    Ok(PyArray1::from_vec(py, values))
}
