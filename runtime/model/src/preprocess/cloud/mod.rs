//! Point-cloud readers: PLY (ASCII and binary, either byte order), PCD (ASCII and binary), NPY
//! (f32/f64 `(N, 3)`) and XYZ text, and [`read_cloud_file`] choosing one by extension. Only
//! `x y z` are read; other properties are skipped.
//!
//! One file per format: `ply.rs` ([`read_ply`]), `pcd.rs` ([`read_pcd`]) and `npy_xyz.rs`
//! ([`read_npy`], [`read_xyz`]); each reader takes the file's bytes (or text) and names its
//! format in every [`PreprocessError::Cloud`] it returns.

use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;

use super::PreprocessError;

mod npy_xyz;
mod pcd;
mod ply;

pub use npy_xyz::{read_npy, read_xyz};
pub use pcd::read_pcd;
pub use ply::{read_ply, write_coloured_ply};

/// The error of a cloud reader: `format` names the reader, `problem` what it refused.
fn bad(format: &'static str, problem: impl Into<String>) -> PreprocessError {
    PreprocessError::Cloud {
        format,
        problem: problem.into(),
    }
}

/// The extensions [`read_cloud_file`] reads, as its errors list them.
pub const CLOUD_EXTENSIONS: &str = ".ply, .pcd, .npy, .xyz, .txt";

/// One of the byte readers ([`read_ply`], [`read_pcd`], [`read_npy`]).
type CloudReader = fn(&[u8]) -> Result<Vec<[f64; 3]>, PreprocessError>;

/// Reads a point cloud from a file, choosing the reader by extension (any case): `.ply`
/// ([`read_ply`]), `.pcd` ([`read_pcd`]), `.npy` ([`read_npy`]), `.xyz` / `.txt`
/// ([`read_xyz`]).
///
/// # Errors
/// [`PreprocessError::CloudExtension`] for another extension (before touching the file),
/// [`PreprocessError::Io`] naming the path when it cannot be read, and the reader's own
/// [`PreprocessError::Cloud`].
pub fn read_cloud_file(path: &Path) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let read: CloudReader = match ext.as_str() {
        "ply" => read_ply,
        "pcd" => read_pcd,
        "npy" => read_npy,
        "xyz" | "txt" => |bytes| {
            let text = core::str::from_utf8(bytes)
                .map_err(|_| bad("xyz", "the file is not UTF-8 text"))?;
            read_xyz(text)
        },
        _ => {
            return Err(PreprocessError::CloudExtension {
                path: path.to_path_buf(),
                supported: CLOUD_EXTENSIONS,
            });
        }
    };
    let bytes = crate::read_file_bounded(path, "point cloud", crate::MAX_CLOUD_FILE_BYTES)
        .map_err(|e| PreprocessError::Io {
            path: path.to_path_buf(),
            reason: e.problem.to_string(),
        })?;
    read(&bytes)
}

#[cfg(test)]
mod tests {
    use super::pcd::tests::pcd;
    use super::*;

    #[test]
    fn cloud_files_dispatch_on_the_extension() {
        let dir = std::env::temp_dir().join(std::format!("unicorrn-cloud-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, bytes: &[u8]| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            path
        };
        let want = vec![[1.0, 2.0, 3.0]];
        let files = [
            write("a.PCD", &pcd("ascii", 1, 1, b"7 1 2 3 0\n")),
            write("a.xyz", b"1 2 3\n"),
            write("a.txt", b"1 2 3 # comment\n"),
            write(
                "a.ply",
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n",
            ),
        ];
        for path in &files {
            assert_eq!(read_cloud_file(path).unwrap(), want, "{}", path.display());
        }
        let obj = write("a.obj", b"v 1 2 3\n");
        let e = read_cloud_file(&obj).unwrap_err();
        assert!(matches!(e, PreprocessError::CloudExtension { .. }));
        assert!(
            e.to_string().contains(".pcd") && e.to_string().contains("a.obj"),
            "{e}"
        );
        let missing = dir.join("missing.npy");
        match read_cloud_file(&missing) {
            Err(PreprocessError::Io { path, .. }) => assert_eq!(path, missing),
            other => panic!("{other:?}"),
        }
        let bad = write("bad.xyz", b"\xff\xfe\n");
        assert!(matches!(
            read_cloud_file(&bad),
            Err(PreprocessError::Cloud { format: "xyz", .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[cfg(test)]
mod asset_tests {
    use super::*;

    fn asset(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/assets/modelnet_pair")
            .join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    #[test]
    fn modelnet_ply_normalises_and_grids_like_the_reference() {
        for side in ["src", "tgt"] {
            let raw = read_ply(&asset(&std::format!("{side}.ply"))).unwrap();
            let raw: Vec<[f32; 3]> = raw.iter().map(|p| p.map(|v| v as f32)).collect();
            let (normed, _) = unicorrn_geometry::normalize_coord(&raw).unwrap();
            let reference = read_npy(&asset(&std::format!("{side}_pcd.npy"))).unwrap();
            assert_eq!(normed.len(), reference.len());
            for (a, b) in normed.iter().zip(&reference) {
                for k in 0..3 {
                    assert!((f64::from(a[k]) - b[k]).abs() <= 4.0 * f64::from(f32::EPSILON));
                }
            }
            let grid = unicorrn_geometry::voxel_coords(&normed, 0.02).unwrap();
            // Stored as float64 with integral values.
            let want = read_npy(&asset(&std::format!("{side}_grid_coord.npy"))).unwrap();
            let ints: Vec<f64> = want.iter().flatten().copied().collect();
            let ours: Vec<f64> = grid.iter().flatten().map(|&v| f64::from(v)).collect();
            assert_eq!(ours, ints, "{side}");
        }
    }
}
