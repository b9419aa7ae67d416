//! hloc's `features.h5` and `matches.h5`, laid out as hloc's own writers lay them out.
//!
//! * `features.h5`: one group per image name (a name with `/` makes nested groups, as
//!   h5py's `create_group` does), holding `keypoints` (N × 2 float32, `(x, y)`) and
//!   `image_size` (2 int64, `(width, height)`): the datasets `hloc/extract_features.py`
//!   writes (`pred["image_size"]` is `np.array(size)` of `(w, h)`, int64) and
//!   `hloc/match_dense.py` reads back.
//! * `matches.h5`: one group per pair under hloc's [`names_to_pair`] key (so a group
//!   `name0'` holding a group `name1'`), holding `matches0` (one int32 per keypoint of
//!   image 0: the keypoint of image 1 it matches, -1 for none) and `matching_scores0`
//!   (float16, one per keypoint of image 0, 0 where unmatched): the dtypes of
//!   `matches_to_matches0` in `hloc/match_dense.py`, the writer for detector-free
//!   matchers (hloc's sparse `match_features.py` writes int16 matches, too small for
//!   dense keypoint sets).
//!
//! Keypoints are in hloc's pixel frame, where pixel `j`'s centre is at `x = j`: hloc adds
//! 0.5 to them on import into COLMAP (`hloc/triangulation.py`, `import_features`:
//! `keypoints += 0.5  # COLMAP origin`) and rescales them about the pixel corner
//! (`(kpts + 0.5) * scale - 0.5` in `extract_features.py` and `match_dense.py`). The
//! pipelines' frame puts pixel `j`'s centre at `j + 0.5` (x = 0 is the image's left edge),
//! so the writer subtracts 0.5 from x and y and the reader adds it back.

use std::path::{Path, PathBuf};

use hdf5_metno::{File, Group};

use crate::SfmError;
use crate::error::pair_label;

/// What hloc's keypoints are shifted by from the pipelines' frame: `hloc = ours - 0.5`.
pub const HLOC_PIXEL_OFFSET: f64 = -0.5;

/// hloc's key of a pair in `matches.h5` (`names_to_pair` in `hloc/utils/parsers.py`):
/// each name with `/` replaced by `-`, joined by `/`.
pub fn names_to_pair(name0: &str, name1: &str) -> String {
    format!("{}/{}", name0.replace('/', "-"), name1.replace('/', "-"))
}

/// hloc's `features.h5`, being written.
pub struct HlocFeatures {
    file: File,
    path: PathBuf,
}

impl HlocFeatures {
    /// A new, empty `features.h5`.
    ///
    /// # Errors
    /// [`SfmError::AlreadyExists`]; [`SfmError::Hdf5`].
    pub fn create(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = new_path(path.as_ref())?;
        let file = File::create_excl(&path).map_err(|e| h5(&path, "creating the file", e))?;
        Ok(Self { file, path })
    }

    /// An existing `features.h5`, to add to (a resumed run).
    ///
    /// # Errors
    /// [`SfmError::Hdf5`] when it cannot be opened for writing.
    pub fn open_existing(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open_rw(&path).map_err(|e| h5(&path, "opening the file", e))?;
        Ok(Self { file, path })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes (or replaces) the keypoints of an image, given in the pipelines' pixel frame,
    /// and its size in pixels.
    ///
    /// # Errors
    /// [`SfmError::InvalidValue`] for an empty name or a position that is not finite in
    /// f32;
    /// [`SfmError::CameraSize`] for a size past `i64::MAX`; [`SfmError::Hdf5`].
    pub fn write_image(
        &mut self,
        name: &str,
        keypoints: &[[f64; 2]],
        (width, height): (u64, u64),
    ) -> Result<(), SfmError> {
        let mut flat = Vec::with_capacity(keypoints.len() * 2);
        for (i, &[x, y]) in keypoints.iter().enumerate() {
            let (hx, hy) = (
                (x + HLOC_PIXEL_OFFSET) as f32,
                (y + HLOC_PIXEL_OFFSET) as f32,
            );
            if !(hx.is_finite() && hy.is_finite()) {
                return Err(SfmError::InvalidValue {
                    owner: format!("image {name:?}"),
                    problem: format!("keypoint {i} at ({x}, {y}) is not finite in float32"),
                });
            }
            flat.extend([hx, hy]);
        }
        let (Ok(w), Ok(h)) = (i64::try_from(width), i64::try_from(height)) else {
            return Err(SfmError::CameraSize { width, height });
        };
        let action = format!("writing the keypoints of {name:?}");
        let group = replace_group(&self.file, name, &self.path, &action)?;
        let err = |e| h5(&self.path, &action, e);
        let ds = group
            .new_dataset::<f32>()
            .shape([keypoints.len(), 2])
            .create("keypoints")
            .map_err(err)?;
        if !flat.is_empty() {
            ds.write_raw(&flat).map_err(err)?;
        }
        group
            .new_dataset::<i64>()
            .shape([2])
            .create("image_size")
            .and_then(|ds| ds.write_raw(&[w, h]))
            .map_err(err)?;
        Ok(())
    }

    /// The names of the images with keypoints (the parents of every `keypoints` dataset,
    /// as hloc's `list_h5_names` finds them), sorted.
    ///
    /// # Errors
    /// [`SfmError::Hdf5`].
    pub fn image_names(&self) -> Result<Vec<String>, SfmError> {
        let mut names = Vec::new();
        collect_parents(&self.file, "keypoints", &mut names)
            .map_err(|e| h5(&self.path, "listing the images", e))?;
        names.sort();
        Ok(names)
    }

    /// The keypoints of an image, back in the pipelines' pixel frame (to resume).
    ///
    /// # Errors
    /// [`SfmError::Malformed`] when they are not N × 2; [`SfmError::Hdf5`] (also when the
    /// image has none).
    pub fn keypoints(&self, name: &str) -> Result<Vec<[f64; 2]>, SfmError> {
        let action = format!("reading the keypoints of {name:?}");
        let ds = self
            .file
            .group(name)
            .and_then(|g| g.dataset("keypoints"))
            .map_err(|e| h5(&self.path, &action, e))?;
        let shape = ds.shape();
        if !(shape.len() == 2 && shape[1] == 2) {
            return Err(SfmError::Malformed {
                path: self.path.clone(),
                problem: format!("the keypoints of {name:?} are {shape:?}, not N × 2"),
            });
        }
        let flat: Vec<f32> = ds.read_raw().map_err(|e| h5(&self.path, &action, e))?;
        Ok(flat
            .chunks_exact(2)
            .map(|p| {
                [
                    f64::from(p[0]) - HLOC_PIXEL_OFFSET,
                    f64::from(p[1]) - HLOC_PIXEL_OFFSET,
                ]
            })
            .collect())
    }

    /// Flushes and closes the file.
    ///
    /// # Errors
    /// [`SfmError::Hdf5`].
    pub fn finish(self) -> Result<(), SfmError> {
        self.file
            .flush()
            .map_err(|e| h5(&self.path, "flushing", e))?;
        self.file.close().map_err(|e| h5(&self.path, "closing", e))
    }
}

/// hloc's `matches.h5`, being written.
pub struct HlocMatches {
    file: File,
    path: PathBuf,
}

impl HlocMatches {
    /// A new, empty `matches.h5`.
    ///
    /// # Errors
    /// [`SfmError::AlreadyExists`]; [`SfmError::Hdf5`].
    pub fn create(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = new_path(path.as_ref())?;
        let file = File::create_excl(&path).map_err(|e| h5(&path, "creating the file", e))?;
        Ok(Self { file, path })
    }

    /// An existing `matches.h5`, to add to (a resumed run).
    ///
    /// # Errors
    /// [`SfmError::Hdf5`] when it cannot be opened for writing.
    pub fn open_existing(path: impl AsRef<Path>) -> Result<Self, SfmError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open_rw(&path).map_err(|e| h5(&path, "opening the file", e))?;
        Ok(Self { file, path })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes (or replaces) the matches of a pair: `matches` are
    /// `[keypoint of image 0, keypoint of image 1]`, each keypoint of image 0 at most once,
    /// with one score each; image 0 has `num_keypoints0` keypoints (the length of
    /// `matches0`).
    ///
    /// # Errors
    /// [`SfmError::SelfPair`]; [`SfmError::LengthMismatch`]; [`SfmError::KeypointIndex`]
    /// for an index of image 0 past `num_keypoints0`; [`SfmError::InvalidValue`] for a
    /// keypoint of image 0 matched twice or a non-finite score;
    /// [`SfmError::TooManyKeypoints`] for an index of image 1 past `i32::MAX`;
    /// [`SfmError::Hdf5`].
    pub fn write_pair(
        &mut self,
        name0: &str,
        name1: &str,
        matches: &[[u32; 2]],
        scores: &[f32],
        num_keypoints0: usize,
    ) -> Result<(), SfmError> {
        let label = pair_label(name0, name1);
        if name0 == name1 {
            return Err(SfmError::SelfPair {
                image: name0.into(),
            });
        }
        if scores.len() != matches.len() {
            return Err(SfmError::LengthMismatch {
                what: "match scores",
                expected: matches.len(),
                got: scores.len(),
            });
        }
        let mut matches0 = vec![-1_i32; num_keypoints0];
        let mut scores0 = vec![half::f16::ZERO; num_keypoints0];
        for (&[i0, i1], &score) in matches.iter().zip(scores) {
            let slot = matches0
                .get_mut(i0 as usize)
                .ok_or_else(|| SfmError::KeypointIndex {
                    pair: label.clone(),
                    image: name0.into(),
                    index: i0,
                    count: num_keypoints0,
                })?;
            if *slot != -1 {
                return Err(SfmError::InvalidValue {
                    owner: format!("pair {label}"),
                    problem: format!("keypoint {i0} of {name0:?} is matched twice"),
                });
            }
            if !score.is_finite() {
                return Err(SfmError::InvalidValue {
                    owner: format!("pair {label}"),
                    problem: format!("the score of keypoint {i0} of {name0:?} is {score}"),
                });
            }
            *slot = i32::try_from(i1).map_err(|_| SfmError::TooManyKeypoints)?;
            scores0[i0 as usize] = half::f16::from_f32(score);
        }
        let action = format!("writing the matches of {label}");
        let group = replace_group(
            &self.file,
            &names_to_pair(name0, name1),
            &self.path,
            &action,
        )?;
        let err = |e| h5(&self.path, &action, e);
        let ds = group
            .new_dataset::<i32>()
            .shape([num_keypoints0])
            .create("matches0")
            .map_err(err)?;
        let sc = group
            .new_dataset::<half::f16>()
            .shape([num_keypoints0])
            .create("matching_scores0")
            .map_err(err)?;
        if num_keypoints0 > 0 {
            ds.write_raw(&matches0).map_err(err)?;
            sc.write_raw(&scores0).map_err(err)?;
        }
        Ok(())
    }

    /// Whether the file holds the pair in either order (hloc's `find_pair`, for the
    /// current key format): what a resumed run skips.
    pub fn has_pair(&self, name0: &str, name1: &str) -> bool {
        [names_to_pair(name0, name1), names_to_pair(name1, name0)]
            .iter()
            .any(|key| {
                self.file
                    .group(key)
                    .is_ok_and(|g| g.link_exists("matches0"))
            })
    }

    /// The keys (`name0'/name1'`) of every pair with `matches0`, sorted. hloc's keys
    /// cannot be turned back into names (`a/b` and `a-b` have one key); use
    /// [`HlocMatches::has_pair`] to test a pair.
    ///
    /// # Errors
    /// [`SfmError::Hdf5`].
    pub fn pair_keys(&self) -> Result<Vec<String>, SfmError> {
        let mut keys = Vec::new();
        collect_parents(&self.file, "matches0", &mut keys)
            .map_err(|e| h5(&self.path, "listing the pairs", e))?;
        keys.sort();
        Ok(keys)
    }

    /// Flushes and closes the file.
    ///
    /// # Errors
    /// [`SfmError::Hdf5`].
    pub fn finish(self) -> Result<(), SfmError> {
        self.file
            .flush()
            .map_err(|e| h5(&self.path, "flushing", e))?;
        self.file.close().map_err(|e| h5(&self.path, "closing", e))
    }
}

fn new_path(path: &Path) -> Result<PathBuf, SfmError> {
    if path.exists() {
        return Err(SfmError::AlreadyExists {
            path: path.to_path_buf(),
        });
    }
    Ok(path.to_path_buf())
}

fn h5(path: &Path, action: &str, source: hdf5_metno::Error) -> SfmError {
    SfmError::Hdf5 {
        path: path.to_path_buf(),
        action: action.into(),
        source,
    }
}

/// A fresh group at the `/`-separated `name` (replacing what was there, as hloc does with
/// `del fd[name]`), creating the groups above it.
fn replace_group(root: &Group, name: &str, path: &Path, action: &str) -> Result<Group, SfmError> {
    let parts: Vec<&str> = name.split('/').filter(|p| !p.is_empty()).collect();
    let Some((last, parents)) = parts.split_last() else {
        return Err(SfmError::InvalidValue {
            owner: format!("{name:?}"),
            problem: "an empty name cannot be an HDF5 group".into(),
        });
    };
    let err = |e| h5(path, action, e);
    let mut group = root.group("/").map_err(err)?;
    for part in parents {
        group = if group.link_exists(part) {
            group.group(part)
        } else {
            group.create_group(part)
        }
        .map_err(err)?;
    }
    if group.link_exists(last) {
        group.unlink(last).map_err(err)?;
    }
    group.create_group(last).map_err(err)
}

/// The paths (relative to the root, no leading `/`) of the groups under `group` that hold
/// a member called `member`.
fn collect_parents(group: &Group, member: &str, out: &mut Vec<String>) -> hdf5_metno::Result<()> {
    for child in group.groups()? {
        if child.link_exists(member) && child.dataset(member).is_ok() {
            out.push(child.name().trim_start_matches('/').to_owned());
        }
        collect_parents(&child, member, out)?;
    }
    Ok(())
}
