//! `unicorrn.Matches`: what `Model.match`, `locate` and `register` return.

use numpy::{PyArray1, PyArray2, PyUntypedArrayMethods as _};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use unicorrn_pipeline::{Coords, MatchSet};

use crate::arrays::{indices, table};

/// The kept correspondences of one request, in the inputs' own units.
///
/// Row ``i`` says that ``queries[i]`` (on the source: pixels ``(x, y)`` of the first image,
/// or points ``(x, y, z)`` of the source cloud) matches ``matches[i]`` (on the target) with
/// raw confidence ``confidence[i]``, and ``index[i]`` is that query's position in the
/// query list (the one given, or the grid / the cloud's points in order).
///
/// Attributes:
///     queries (numpy.ndarray): ``(N, 2)`` or ``(N, 3)`` float64.
///     matches (numpy.ndarray): ``(N, 2)`` or ``(N, 3)`` float64.
///     confidence (numpy.ndarray): ``(N,)`` float32, the model's raw ``info`` logit
///         (unbounded; the official examples keep ``>= 3.8``).
///     index (numpy.ndarray): ``(N,)`` int64.
///     pose (dict | None): the pose when one was asked for (``intrinsics`` given, or always
///         for ``register``), with the keys of the CLI's JSON ``pose``, or
///         ``{"error": message}`` when it could not be estimated.
///     direction (str): ``"img2img"``, ``"img2pcd"``, ``"pcd2img"`` or ``"pcd2pcd"``.
///     query_space (str): ``"pixels"`` or ``"points"``; match_space likewise.
///     seconds (float): how long the request ran (as the CLI's ``seconds``).
///     started_at (float): when it started, in ``time.time()`` seconds.
#[pyclass(module = "unicorrn", name = "Matches", frozen)]
pub(crate) struct Matches {
    #[pyo3(get)]
    queries: Py<PyArray2<f64>>,
    #[pyo3(get)]
    matches: Py<PyArray2<f64>>,
    #[pyo3(get)]
    confidence: Py<PyArray1<f32>>,
    #[pyo3(get)]
    index: Py<PyArray1<i64>>,
    #[pyo3(get)]
    pose: Option<Py<PyDict>>,
    #[pyo3(get)]
    direction: &'static str,
    #[pyo3(get)]
    query_space: &'static str,
    #[pyo3(get)]
    match_space: &'static str,
    #[pyo3(get)]
    seconds: f64,
    #[pyo3(get)]
    started_at: f64,
}

fn coords<'py>(py: Python<'py>, c: &Coords) -> PyResult<Bound<'py, PyArray2<f64>>> {
    match c {
        Coords::Pixels(p) => table(py, p),
        Coords::Points(p) => table(py, p),
    }
}

impl Matches {
    /// The result of `set`, with its pose, direction and timing.
    pub(crate) fn new(
        py: Python<'_>,
        set: &MatchSet,
        pose: Option<Bound<'_, PyDict>>,
        direction: &'static str,
        (started_at, seconds): (f64, f64),
    ) -> PyResult<Self> {
        Ok(Self {
            queries: coords(py, &set.queries)?.unbind(),
            matches: coords(py, &set.matches)?.unbind(),
            confidence: PyArray1::from_slice(py, &set.confidence).unbind(),
            index: indices(py, &set.index)?.unbind(),
            pose: pose.map(Bound::unbind),
            direction,
            query_space: set.queries.space(),
            match_space: set.matches.space(),
            seconds,
            started_at,
        })
    }
}

#[pymethods]
impl Matches {
    fn __len__(&self, py: Python<'_>) -> usize {
        self.confidence.bind(py).len()
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = |a: &Py<PyArray2<f64>>| match a.bind(py).shape() {
            [rows, cols] => format!("({rows}, {cols})"),
            other => format!("{other:?}"),
        };
        let pose = match &self.pose {
            None => "none".to_owned(),
            Some(d) => match d.bind(py).get_item("num_inliers") {
                Ok(Some(n)) => format!("{n} inliers"),
                _ => "error".to_owned(),
            },
        };
        format!(
            "Matches({}, {} matches, queries: {} {}, matches: {} {}, pose: {pose})",
            self.direction,
            self.__len__(py),
            self.query_space,
            shape(&self.queries),
            self.match_space,
            shape(&self.matches),
        )
    }
}
